//! The `Link` trait at the carrier boundary (feature `std`): a link moves opaque chunks of
//! bytes (normally one MAVLink frame per `send`; a `recv` may return one datagram or any chunk
//! of a byte stream — [`crate::carrier::Carrier::push_bytes`] reassembles frames either way).
//!
//! The trait is object-safe (`Box<dyn Link>`, `Arc<dyn Link>`) and `&self`-based, so one task
//! can send while another receives. Implementations: [`UdpLink`] (`udpin:HOST:PORT` listens;
//! `udpout:HOST:PORT` sends to that address) and [`MemoryLink`] (an in-process pair for tests).
//! Middleware (impairment, logging) wraps a `Box<dyn Link>` and implements `Link` itself; the
//! ground's serial link lives beside its service (`sagscope_companion::ingest::serial`).
//!
//! Several far ends on one link (several vehicles sending to one `udpin` port):
//! [`Link::recv_from`] says which [`LinkPeer`] a chunk came from and [`Link::send_to`] answers
//! that one. A plain [`Link::send`] on a listening UDP link goes to the last peer heard. Links
//! with a single far end keep the default methods ([`LinkPeer::Only`]).

use std::future::Future;
use std::io;
use std::net::{SocketAddr, ToSocketAddrs};
use std::pin::Pin;
use std::sync::{Arc, Mutex};

use tokio::net::UdpSocket;
use tokio::sync::mpsc;

/// The future a [`Link`] method returns.
pub type LinkFuture<'a, T> = Pin<Box<dyn Future<Output = io::Result<T>> + Send + 'a>>;

/// Largest chunk a link passes in one call (a UDP datagram).
pub const MAX_LINK_CHUNK: usize = 65_536;

/// The far end a received chunk came from, as far as the link can tell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub enum LinkPeer {
    /// The link has one far end (serial line, `udpout`, memory pair).
    #[default]
    Only,
    /// The UDP source address of the datagram.
    Udp(SocketAddr),
}

/// A bidirectional byte-chunk transport.
pub trait Link: Send + Sync {
    /// Send `bytes` as one unit (one UDP datagram).
    fn send<'a>(&'a self, bytes: &'a [u8]) -> LinkFuture<'a, ()>;
    /// Wait for the next chunk, copy it into `buf` and return its length (truncated to `buf`).
    fn recv<'a>(&'a self, buf: &'a mut [u8]) -> LinkFuture<'a, usize>;

    /// Like [`Link::recv`], and also says which far end sent the chunk (default: [`LinkPeer::Only`]).
    fn recv_from<'a>(&'a self, buf: &'a mut [u8]) -> LinkFuture<'a, (usize, LinkPeer)> {
        Box::pin(async move { Ok((self.recv(buf).await?, LinkPeer::Only)) })
    }

    /// Send `bytes` to one far end, as named by [`Link::recv_from`] (default: [`Link::send`]).
    fn send_to<'a>(&'a self, peer: LinkPeer, bytes: &'a [u8]) -> LinkFuture<'a, ()> {
        let _ = peer;
        self.send(bytes)
    }
}

impl<L: Link + ?Sized> Link for Box<L> {
    fn send<'a>(&'a self, bytes: &'a [u8]) -> LinkFuture<'a, ()> {
        (**self).send(bytes)
    }
    fn recv<'a>(&'a self, buf: &'a mut [u8]) -> LinkFuture<'a, usize> {
        (**self).recv(buf)
    }
    fn recv_from<'a>(&'a self, buf: &'a mut [u8]) -> LinkFuture<'a, (usize, LinkPeer)> {
        (**self).recv_from(buf)
    }
    fn send_to<'a>(&'a self, peer: LinkPeer, bytes: &'a [u8]) -> LinkFuture<'a, ()> {
        (**self).send_to(peer, bytes)
    }
}

impl<L: Link + ?Sized> Link for Arc<L> {
    fn send<'a>(&'a self, bytes: &'a [u8]) -> LinkFuture<'a, ()> {
        (**self).send(bytes)
    }
    fn recv<'a>(&'a self, buf: &'a mut [u8]) -> LinkFuture<'a, usize> {
        (**self).recv(buf)
    }
    fn recv_from<'a>(&'a self, buf: &'a mut [u8]) -> LinkFuture<'a, (usize, LinkPeer)> {
        (**self).recv_from(buf)
    }
    fn send_to<'a>(&'a self, peer: LinkPeer, bytes: &'a [u8]) -> LinkFuture<'a, ()> {
        (**self).send_to(peer, bytes)
    }
}

/// A parsed link address.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkAddress {
    /// `udpin:HOST:PORT`: bind there; [`Link::send`] replies to whoever sent last,
    /// [`Link::send_to`] to a named sender.
    UdpIn(SocketAddr),
    /// `udpout:HOST:PORT`: send there from an ephemeral port.
    UdpOut(SocketAddr),
}

/// A link address that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum LinkAddressError {
    /// Unknown scheme.
    #[error("link address `{0}` must start with udpin: or udpout:")]
    UnknownScheme(String),
    /// HOST:PORT does not resolve.
    #[error("cannot resolve `{address}`: {reason}")]
    Resolve {
        /// The HOST:PORT part.
        address: String,
        /// Why.
        reason: String,
    },
}

impl LinkAddress {
    /// Parse `udpin:HOST:PORT` or `udpout:HOST:PORT`.
    pub fn parse(text: &str) -> Result<Self, LinkAddressError> {
        let (scheme, rest) = text
            .split_once(':')
            .ok_or_else(|| LinkAddressError::UnknownScheme(text.to_owned()))?;
        let resolve = |rest: &str| -> Result<SocketAddr, LinkAddressError> {
            let mut addrs = rest
                .to_socket_addrs()
                .map_err(|e| LinkAddressError::Resolve {
                    address: rest.to_owned(),
                    reason: e.to_string(),
                })?;
            addrs.next().ok_or_else(|| LinkAddressError::Resolve {
                address: rest.to_owned(),
                reason: "no address".to_owned(),
            })
        };
        match scheme {
            "udpin" => Ok(Self::UdpIn(resolve(rest)?)),
            "udpout" => Ok(Self::UdpOut(resolve(rest)?)),
            _ => Err(LinkAddressError::UnknownScheme(text.to_owned())),
        }
    }
}

/// UDP link (tokio).
pub struct UdpLink {
    socket: UdpSocket,
    fixed_peer: Option<SocketAddr>,
    last_peer: Mutex<Option<SocketAddr>>,
}

impl UdpLink {
    /// Open a link for `address` (see [`LinkAddress`]).
    pub async fn open(address: &LinkAddress) -> io::Result<Self> {
        match *address {
            LinkAddress::UdpIn(bind) => Ok(Self {
                socket: UdpSocket::bind(bind).await?,
                fixed_peer: None,
                last_peer: Mutex::new(None),
            }),
            LinkAddress::UdpOut(peer) => {
                let any: SocketAddr = if peer.is_ipv4() {
                    ([0, 0, 0, 0], 0).into()
                } else {
                    (std::net::Ipv6Addr::UNSPECIFIED, 0).into()
                };
                Ok(Self {
                    socket: UdpSocket::bind(any).await?,
                    fixed_peer: Some(peer),
                    last_peer: Mutex::new(None),
                })
            }
        }
    }

    /// Parse and open `udpin:HOST:PORT` / `udpout:HOST:PORT`.
    pub async fn open_str(address: &str) -> io::Result<Self> {
        let address = LinkAddress::parse(address)
            .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e))?;
        Self::open(&address).await
    }

    /// The local socket address.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    fn peer(&self) -> Option<SocketAddr> {
        self.fixed_peer
            .or_else(|| self.last_peer.lock().ok().and_then(|peer| *peer))
    }
}

impl Link for UdpLink {
    fn send<'a>(&'a self, bytes: &'a [u8]) -> LinkFuture<'a, ()> {
        Box::pin(async move {
            let peer = self.peer().ok_or_else(|| {
                io::Error::new(
                    io::ErrorKind::NotConnected,
                    "udpin link has not heard from a peer yet",
                )
            })?;
            self.socket.send_to(bytes, peer).await.map(|_| ())
        })
    }

    fn recv<'a>(&'a self, buf: &'a mut [u8]) -> LinkFuture<'a, usize> {
        Box::pin(async move { Ok(self.recv_from(buf).await?.0) })
    }

    fn recv_from<'a>(&'a self, buf: &'a mut [u8]) -> LinkFuture<'a, (usize, LinkPeer)> {
        Box::pin(async move {
            let (len, from) = self.socket.recv_from(buf).await?;
            if self.fixed_peer.is_none()
                && let Ok(mut peer) = self.last_peer.lock()
            {
                *peer = Some(from);
            }
            Ok((len, LinkPeer::Udp(from)))
        })
    }

    fn send_to<'a>(&'a self, peer: LinkPeer, bytes: &'a [u8]) -> LinkFuture<'a, ()> {
        match peer {
            LinkPeer::Udp(to) => {
                Box::pin(async move { self.socket.send_to(bytes, to).await.map(|_| ()) })
            }
            LinkPeer::Only => self.send(bytes),
        }
    }
}

/// One end of an in-memory link pair ([`MemoryLink::pair`]).
pub struct MemoryLink {
    tx: mpsc::UnboundedSender<Vec<u8>>,
    rx: tokio::sync::Mutex<mpsc::UnboundedReceiver<Vec<u8>>>,
}

impl MemoryLink {
    /// Two connected ends: what one sends, the other receives, chunk for chunk.
    pub fn pair() -> (Self, Self) {
        let (a_tx, a_rx) = mpsc::unbounded_channel();
        let (b_tx, b_rx) = mpsc::unbounded_channel();
        (
            Self {
                tx: a_tx,
                rx: tokio::sync::Mutex::new(b_rx),
            },
            Self {
                tx: b_tx,
                rx: tokio::sync::Mutex::new(a_rx),
            },
        )
    }
}

impl Link for MemoryLink {
    fn send<'a>(&'a self, bytes: &'a [u8]) -> LinkFuture<'a, ()> {
        Box::pin(async move {
            self.tx
                .send(bytes.to_vec())
                .map_err(|_| io::Error::new(io::ErrorKind::BrokenPipe, "memory link peer dropped"))
        })
    }

    fn recv<'a>(&'a self, buf: &'a mut [u8]) -> LinkFuture<'a, usize> {
        Box::pin(async move {
            let chunk = self.rx.lock().await.recv().await.ok_or_else(|| {
                io::Error::new(io::ErrorKind::UnexpectedEof, "memory link peer dropped")
            })?;
            let len = chunk.len().min(buf.len());
            buf[..len].copy_from_slice(&chunk[..len]);
            Ok(len)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two senders on one listening port: `send_to` answers each one, `send` the last one heard.
    #[tokio::test]
    async fn udpin_answers_each_peer_by_address() {
        let ground = UdpLink::open_str("udpin:127.0.0.1:0").await.unwrap();
        let target = format!("udpout:{}", ground.local_addr().unwrap());
        let a = UdpLink::open_str(&target).await.unwrap();
        let b = UdpLink::open_str(&target).await.unwrap();
        let mut buf = [0u8; 64];

        a.send(b"from a").await.unwrap();
        let (n, peer_a) = ground.recv_from(&mut buf).await.unwrap();
        assert_eq!(&buf[..n], b"from a");
        b.send(b"from b").await.unwrap();
        let (n, peer_b) = ground.recv_from(&mut buf).await.unwrap();
        assert_eq!(&buf[..n], b"from b");
        // `a` bound 0.0.0.0:PORT; the ground sees it as 127.0.0.1:PORT.
        let a_seen = SocketAddr::from(([127, 0, 0, 1], a.local_addr().unwrap().port()));
        assert_eq!(peer_a, LinkPeer::Udp(a_seen));
        assert_ne!(peer_a, peer_b);

        ground.send_to(peer_a, b"to a").await.unwrap();
        ground.send_to(peer_b, b"to b").await.unwrap();
        ground.send(b"to last").await.unwrap();
        let n = a.recv(&mut buf).await.unwrap();
        assert_eq!(&buf[..n], b"to a");
        let n = b.recv(&mut buf).await.unwrap();
        assert_eq!(&buf[..n], b"to b");
        let n = b.recv(&mut buf).await.unwrap();
        assert_eq!(&buf[..n], b"to last");
    }

    /// Links with one far end say so, and `send_to` falls back to `send`.
    #[tokio::test]
    async fn memory_link_has_one_peer() {
        let (x, y) = MemoryLink::pair();
        x.send_to(LinkPeer::Only, b"hi").await.unwrap();
        let mut buf = [0u8; 8];
        assert_eq!(y.recv_from(&mut buf).await.unwrap(), (2, LinkPeer::Only));
    }
}
