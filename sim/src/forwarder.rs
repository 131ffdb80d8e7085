//! UDP-to-UDP forwarder through an impaired link, both directions, in wall-clock time.
//!
//! Datagrams arriving on `listen` go to `forward` through one [`ImpairedChannel`]; replies arriving from
//! `forward` go back to the last peer seen on `listen` through a second channel (seed + 1).

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use crate::link::{DuplexCounters, ImpairedChannel, LinkImpairment};

/// Counters of both directions: `uplink` = listen → forward, `downlink` = forward → listen peer.
pub type ForwarderCounters = DuplexCounters;

/// Runs the forwarder for `seconds` (or forever).
pub fn run(
    listen: SocketAddr,
    forward: SocketAddr,
    cfg: LinkImpairment,
    seed: u64,
    seconds: Option<f64>,
) -> std::io::Result<ForwarderCounters> {
    let front = UdpSocket::bind(listen)?;
    let back = UdpSocket::bind(SocketAddr::new(
        if forward.is_ipv4() {
            [0, 0, 0, 0].into()
        } else {
            [0u16; 8].into()
        },
        0,
    ))?;
    front.set_nonblocking(true)?;
    back.set_nonblocking(true)?;
    let mut up = ImpairedChannel::new(cfg, seed);
    let mut down = ImpairedChannel::new(cfg, seed.wrapping_add(1));
    let mut peer: Option<SocketAddr> = None;
    let start = Instant::now();
    let mut buf = vec![0u8; 65536];
    loop {
        let now_us = start.elapsed().as_micros() as u64;
        if seconds.is_some_and(|s| now_us as f64 / 1e6 > s) {
            break;
        }
        let mut busy = false;
        while let Ok((n, from)) = front.recv_from(&mut buf) {
            peer = Some(from);
            up.send(now_us, &buf[..n]);
            busy = true;
        }
        while let Ok((n, from)) = back.recv_from(&mut buf) {
            if from == forward {
                down.send(now_us, &buf[..n]);
                busy = true;
            }
        }
        while let Some(p) = up.poll(now_us) {
            let _ = back.send_to(&p, forward);
        }
        if let Some(peer) = peer {
            while let Some(p) = down.poll(now_us) {
                let _ = front.send_to(&p, peer);
            }
        }
        if !busy {
            std::thread::sleep(Duration::from_micros(500));
        }
    }
    Ok(ForwarderCounters {
        uplink: up.counters(),
        downlink: down.counters(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn forwards_over_loopback_with_loss() {
        let sink = UdpSocket::bind("127.0.0.1:0").unwrap();
        let forward = sink.local_addr().unwrap();
        let probe = UdpSocket::bind("127.0.0.1:0").unwrap();
        let listen = probe.local_addr().unwrap();
        drop(probe);
        let cfg = LinkImpairment {
            loss: 0.5,
            ..Default::default()
        };
        let h = std::thread::spawn(move || run(listen, forward, cfg, 3, Some(1.5)).unwrap());
        std::thread::sleep(Duration::from_millis(200));
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        for i in 0..400u32 {
            tx.send_to(&i.to_le_bytes(), listen).unwrap();
            if i % 10 == 9 {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        sink.set_read_timeout(Some(Duration::from_millis(600)))
            .unwrap();
        let mut got = 0;
        let mut b = [0u8; 16];
        while sink.recv_from(&mut b).is_ok() {
            got += 1;
        }
        let c = h.join().unwrap();
        assert_eq!(c.uplink.offered, 400);
        assert_eq!(got as u64, c.uplink.delivered);
        assert!((140..260).contains(&got), "{got}");
    }
}
