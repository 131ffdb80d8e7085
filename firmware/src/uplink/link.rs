//! The datagram carrier under the uplink: one datagram (≤ 128 bytes, see
//! `sagscope_protocol::fragment`) per signed MAVLink TUNNEL message on the real link; an
//! in-memory pair in tests.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

/// A carrier failure. Never fatal for the uplink: it counts and retries.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// Socket / serial error.
    #[error("link i/o: {0}")]
    Io(#[from] std::io::Error),
    /// The carrier refused the datagram or the frame (too long, bad signature, …).
    #[error("link: {0}")]
    Other(String),
}

/// Datagram transport used by [`super::Uplink`].
pub trait DatagramLink: Send {
    /// Send one datagram.
    fn send(&mut self, datagram: &[u8]) -> Result<(), LinkError>;
    /// A received datagram, if one is waiting (never blocks long).
    fn try_recv(&mut self) -> Result<Option<Vec<u8>>, LinkError>;
}

impl<L: DatagramLink + ?Sized> DatagramLink for Box<L> {
    fn send(&mut self, datagram: &[u8]) -> Result<(), LinkError> {
        (**self).send(datagram)
    }
    fn try_recv(&mut self) -> Result<Option<Vec<u8>>, LinkError> {
        (**self).try_recv()
    }
}

#[derive(Debug, Default)]
struct Queues {
    up: VecDeque<Vec<u8>>,
    down: VecDeque<Vec<u8>>,
    up_open: bool,
    down_open: bool,
}

/// One end of an in-memory datagram pair with switchable outages (tests).
#[derive(Clone, Debug)]
pub struct MemoryLink {
    queues: Arc<Mutex<Queues>>,
    is_air: bool,
}

/// A connected (air, ground) pair of [`MemoryLink`]s.
pub fn memory_pair() -> (MemoryLink, MemoryLink) {
    let queues = Arc::new(Mutex::new(Queues {
        up_open: true,
        down_open: true,
        ..Default::default()
    }));
    (
        MemoryLink {
            queues: queues.clone(),
            is_air: true,
        },
        MemoryLink {
            queues,
            is_air: false,
        },
    )
}

impl MemoryLink {
    /// Open or cut both directions (datagrams sent during a cut are lost).
    pub fn set_connected(&self, connected: bool) {
        let mut q = self.queues.lock().unwrap_or_else(|e| e.into_inner());
        q.up_open = connected;
        q.down_open = connected;
    }
}

impl DatagramLink for MemoryLink {
    fn send(&mut self, datagram: &[u8]) -> Result<(), LinkError> {
        let mut q = self.queues.lock().unwrap_or_else(|e| e.into_inner());
        let (open, queue) = if self.is_air {
            (q.up_open, &mut q.up)
        } else {
            (q.down_open, &mut q.down)
        };
        if open && queue.len() < 4096 {
            queue.push_back(datagram.to_vec());
        }
        Ok(())
    }

    fn try_recv(&mut self) -> Result<Option<Vec<u8>>, LinkError> {
        let mut q = self.queues.lock().unwrap_or_else(|e| e.into_inner());
        Ok(if self.is_air {
            q.down.pop_front()
        } else {
            q.up.pop_front()
        })
    }
}
