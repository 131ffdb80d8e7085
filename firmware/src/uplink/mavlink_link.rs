//! The real uplink carrier: each datagram in one signed MAVLink 2 TUNNEL frame (the protocol
//! crate's sans-IO [`Carrier`]) over UDP (`udpout:HOST:PORT` sends there; `udpin:HOST:PORT`
//! listens and answers the last peer heard) or a serial port (`serial:/dev/ttyAMA0:921600`).
//! Unsigned, wrongly signed and replayed frames from the ground are dropped and counted by the
//! carrier. All I/O is non-blocking so the uplink loop never stalls on the radio.

use super::link::{DatagramLink, LinkError};
use sagscope_protocol::carrier::{Carrier, CarrierConfig, CarrierStats};
use std::collections::VecDeque;
use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::Duration;

enum Transport {
    Udp {
        socket: UdpSocket,
        fixed_peer: Option<SocketAddr>,
        last_peer: Option<SocketAddr>,
    },
    Serial(Box<dyn serialport::SerialPort>),
}

/// A signed MAVLink TUNNEL link.
pub struct MavlinkLink {
    carrier: Carrier,
    transport: Transport,
    received: VecDeque<Vec<u8>>,
    buf: Vec<u8>,
}

fn resolve(text: &str) -> Result<SocketAddr, LinkError> {
    text.to_socket_addrs()
        .map_err(LinkError::Io)?
        .next()
        .ok_or_else(|| LinkError::Other(format!("cannot resolve {text:?}")))
}

impl MavlinkLink {
    /// Open `udpin:HOST:PORT`, `udpout:HOST:PORT` or `serial:DEVICE:BAUD`.
    pub fn open(address: &str, carrier: CarrierConfig) -> Result<Self, LinkError> {
        let (scheme, rest) = address
            .split_once(':')
            .ok_or_else(|| LinkError::Other(format!("bad link address {address:?}")))?;
        let transport = match scheme {
            "udpin" => {
                let socket = UdpSocket::bind(resolve(rest)?)?;
                socket.set_nonblocking(true)?;
                Transport::Udp {
                    socket,
                    fixed_peer: None,
                    last_peer: None,
                }
            }
            "udpout" => {
                let peer = resolve(rest)?;
                let any: SocketAddr = if peer.is_ipv4() {
                    ([0, 0, 0, 0], 0).into()
                } else {
                    (std::net::Ipv6Addr::UNSPECIFIED, 0).into()
                };
                let socket = UdpSocket::bind(any)?;
                socket.set_nonblocking(true)?;
                Transport::Udp {
                    socket,
                    fixed_peer: Some(peer),
                    last_peer: None,
                }
            }
            "serial" => {
                let (device, baud) = rest.rsplit_once(':').ok_or_else(|| {
                    LinkError::Other(format!("serial address needs :BAUD: {address:?}"))
                })?;
                let baud: u32 = baud
                    .parse()
                    .map_err(|_| LinkError::Other(format!("bad baud rate {baud:?}")))?;
                let port = serialport::new(device, baud)
                    .timeout(Duration::from_millis(0))
                    .open()
                    .map_err(|e| LinkError::Other(format!("serial {device}: {e}")))?;
                Transport::Serial(port)
            }
            _ => {
                return Err(LinkError::Other(format!(
                    "unknown link scheme in {address:?}"
                )));
            }
        };
        Ok(Self {
            carrier: Carrier::new(carrier),
            transport,
            received: VecDeque::new(),
            buf: vec![0u8; 4096],
        })
    }

    /// The carrier's counters (signature failures, replays, CRC errors…).
    pub fn carrier_stats(&self) -> CarrierStats {
        self.carrier.stats()
    }

    /// Local UDP address (tests).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        match &self.transport {
            Transport::Udp { socket, .. } => socket.local_addr().ok(),
            Transport::Serial(_) => None,
        }
    }

    fn pump(&mut self) -> Result<(), LinkError> {
        // Bounded: at most 64 reads per call.
        for _ in 0..64 {
            let n = match &mut self.transport {
                Transport::Udp {
                    socket,
                    fixed_peer,
                    last_peer,
                } => match socket.recv_from(&mut self.buf) {
                    Ok((n, from)) => {
                        if fixed_peer.is_none() {
                            *last_peer = Some(from);
                        }
                        n
                    }
                    Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(()),
                    // ICMP port unreachable surfaces here on Linux when the ground is gone.
                    Err(e) if e.kind() == ErrorKind::ConnectionRefused => return Ok(()),
                    Err(e) => return Err(e.into()),
                },
                Transport::Serial(port) => match port.read(&mut self.buf) {
                    Ok(0) => return Ok(()),
                    Ok(n) => n,
                    Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                        return Ok(());
                    }
                    Err(e) => return Err(e.into()),
                },
            };
            let chunk = self.buf[..n].to_vec();
            for d in self.carrier.datagrams_from(&chunk) {
                if self.received.len() < 1024 {
                    self.received.push_back(d);
                }
            }
        }
        Ok(())
    }
}

impl DatagramLink for MavlinkLink {
    fn send(&mut self, datagram: &[u8]) -> Result<(), LinkError> {
        let frame = self
            .carrier
            .encode_tunnel(datagram)
            .map_err(|e| LinkError::Other(e.to_string()))?;
        match &mut self.transport {
            Transport::Udp {
                socket,
                fixed_peer,
                last_peer,
            } => {
                let Some(peer) = fixed_peer.or(*last_peer) else {
                    return Err(LinkError::Other(
                        "udpin link has not heard from the ground yet".into(),
                    ));
                };
                match socket.send_to(&frame, peer) {
                    Ok(_) => Ok(()),
                    Err(e) => Err(e.into()),
                }
            }
            Transport::Serial(port) => port.write_all(&frame).map_err(LinkError::Io),
        }
    }

    fn try_recv(&mut self) -> Result<Option<Vec<u8>>, LinkError> {
        if self.received.is_empty() {
            self.pump()?;
        }
        Ok(self.received.pop_front())
    }
}
