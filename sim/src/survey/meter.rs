//! A byte-counting UDP relay between the onboard and the link emulator, so the survey measures what the
//! radio would carry: the signed MAVLink 2 frames of every datagram, both directions (UDP/IP headers are
//! not counted; a radio modem carries the MAVLink bytes).

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Counters of the relay.
#[derive(Debug, Default)]
pub struct LinkMeter {
    /// Onboard → ground bytes.
    pub up_bytes: AtomicU64,
    /// Onboard → ground datagrams.
    pub up_datagrams: AtomicU64,
    /// Ground → onboard bytes.
    pub down_bytes: AtomicU64,
    /// Ground → onboard datagrams.
    pub down_datagrams: AtomicU64,
    stop: AtomicBool,
}

/// A copy of the counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounts {
    /// Onboard → ground bytes.
    pub up_bytes: u64,
    /// Onboard → ground datagrams.
    pub up_datagrams: u64,
    /// Ground → onboard bytes.
    pub down_bytes: u64,
    /// Ground → onboard datagrams.
    pub down_datagrams: u64,
}

impl LinkMeter {
    /// The counters now.
    pub fn counts(&self) -> LinkCounts {
        LinkCounts {
            up_bytes: self.up_bytes.load(Ordering::Relaxed),
            up_datagrams: self.up_datagrams.load(Ordering::Relaxed),
            down_bytes: self.down_bytes.load(Ordering::Relaxed),
            down_datagrams: self.down_datagrams.load(Ordering::Relaxed),
        }
    }

    /// Stops the relay threads (within their 100 ms poll).
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// Relays datagrams arriving on `listen` to `forward` and the replies back to the last sender, counting both
/// directions, on two threads until [`LinkMeter::stop`].
pub fn spawn(listen: SocketAddr, forward: SocketAddr) -> std::io::Result<Arc<LinkMeter>> {
    let front = UdpSocket::bind(listen)?;
    let back = UdpSocket::bind(SocketAddr::new(listen.ip(), 0))?;
    back.connect(forward)?;
    let poll = Some(Duration::from_millis(100));
    front.set_read_timeout(poll)?;
    back.set_read_timeout(poll)?;
    let meter = Arc::new(LinkMeter::default());
    let peer: Arc<Mutex<Option<SocketAddr>>> = Arc::new(Mutex::new(None));
    let (front2, back2) = (front.try_clone()?, back.try_clone()?);
    let (m_up, p_up) = (meter.clone(), peer.clone());
    std::thread::Builder::new()
        .name("meter-up".into())
        .spawn(move || {
            let mut buf = vec![0u8; 65536];
            while !m_up.stop.load(Ordering::Relaxed) {
                let Ok((n, from)) = front.recv_from(&mut buf) else {
                    continue;
                };
                if let Ok(mut p) = p_up.lock() {
                    *p = Some(from);
                }
                m_up.up_bytes.fetch_add(n as u64, Ordering::Relaxed);
                m_up.up_datagrams.fetch_add(1, Ordering::Relaxed);
                let _ = back.send(&buf[..n]);
            }
        })?;
    let m_down = meter.clone();
    std::thread::Builder::new()
        .name("meter-down".into())
        .spawn(move || {
            let mut buf = vec![0u8; 65536];
            while !m_down.stop.load(Ordering::Relaxed) {
                let Ok(n) = back2.recv(&mut buf) else {
                    continue;
                };
                let to = peer.lock().ok().and_then(|p| *p);
                if let Some(to) = to {
                    m_down.down_bytes.fetch_add(n as u64, Ordering::Relaxed);
                    m_down.down_datagrams.fetch_add(1, Ordering::Relaxed);
                    let _ = front2.send_to(&buf[..n], to);
                }
            }
        })?;
    Ok(meter)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relays_and_counts_both_ways() {
        let server = UdpSocket::bind("127.0.0.1:0").unwrap();
        server
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        let listen: SocketAddr = UdpSocket::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap();
        let meter = spawn(listen, server.local_addr().unwrap()).unwrap();
        let client = UdpSocket::bind("127.0.0.1:0").unwrap();
        client
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        client.send_to(&[1u8; 100], listen).unwrap();
        let mut buf = [0u8; 256];
        let (n, relay) = server.recv_from(&mut buf).unwrap();
        assert_eq!(n, 100);
        server.send_to(&[2u8; 30], relay).unwrap();
        let n = client.recv(&mut buf).unwrap();
        assert_eq!((n, buf[0]), (30, 2));
        assert_eq!(
            meter.counts(),
            LinkCounts {
                up_bytes: 100,
                up_datagrams: 1,
                down_bytes: 30,
                down_datagrams: 1
            }
        );
        meter.stop();
    }
}
