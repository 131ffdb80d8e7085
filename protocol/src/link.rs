//! The `Link` trait at the carrier boundary (feature `std`): a link moves opaque chunks of
//! bytes (normally one MAVLink frame per `send`; a `recv` may return one datagram or any chunk
//! of a byte stream — [`crate::carrier::Carrier::push_bytes`] reassembles frames either way).
//!
//! The trait is object-safe (`Box<dyn Link>`, `Arc<dyn Link>`) and `&self`-based, so one task
//! can send while another receives. Implementations: [`UdpLink`] (`udpin:HOST:PORT` listens and
//! answers the last peer heard; `udpout:HOST:PORT` sends to that address) and [`MemoryLink`]
//! (an in-process pair for tests). Middleware (impairment, logging) wraps a `Box<dyn Link>` and
//! implements `Link` itself; a serial implementation can be added beside UDP.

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

/// A bidirectional byte-chunk transport.
pub trait Link: Send + Sync {
    /// Send `bytes` as one unit (one UDP datagram).
    fn send<'a>(&'a self, bytes: &'a [u8]) -> LinkFuture<'a, ()>;
    /// Wait for the next chunk, copy it into `buf` and return its length (truncated to `buf`).
    fn recv<'a>(&'a self, buf: &'a mut [u8]) -> LinkFuture<'a, usize>;
}

impl<L: Link + ?Sized> Link for Box<L> {
    fn send<'a>(&'a self, bytes: &'a [u8]) -> LinkFuture<'a, ()> {
        (**self).send(bytes)
    }
    fn recv<'a>(&'a self, buf: &'a mut [u8]) -> LinkFuture<'a, usize> {
        (**self).recv(buf)
    }
}

impl<L: Link + ?Sized> Link for Arc<L> {
    fn send<'a>(&'a self, bytes: &'a [u8]) -> LinkFuture<'a, ()> {
        (**self).send(bytes)
    }
    fn recv<'a>(&'a self, buf: &'a mut [u8]) -> LinkFuture<'a, usize> {
        (**self).recv(buf)
    }
}

/// A parsed link address.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkAddress {
    /// `udpin:HOST:PORT`: bind there, reply to whoever sent last.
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
        Box::pin(async move {
            let (len, from) = self.socket.recv_from(buf).await?;
            if self.fixed_peer.is_none()
                && let Ok(mut peer) = self.last_peer.lock()
            {
                *peer = Some(from);
            }
            Ok(len)
        })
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
