//! A serial line (telemetry radio, USB-UART) as a [`Link`]: `serial:/dev/ttyUSB0:57600`.
//!
//! The `serialport` crate is blocking, so a reader thread reads the port with a short timeout and hands
//! the bytes to the async side through a bounded channel; writes run on tokio's blocking pool. A serial
//! line is a byte stream: a `recv` returns whatever arrived (part of a frame, several frames), and the
//! carrier reassembles MAVLink frames from it as for UDP. The line has one far end, so the
//! [`Link::recv_from`] / [`Link::send_to`] defaults ([`sagscope_protocol::link::LinkPeer::Only`]) apply.

use std::io::{self, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use sagscope_protocol::link::{Link, LinkFuture};
use serialport::SerialPort;
use tokio::sync::mpsc;

/// How long one blocking read waits before the reader thread checks whether the link was dropped.
const READ_POLL: Duration = Duration::from_millis(50);
/// Largest chunk the reader thread reads at once.
const READ_CHUNK: usize = 4096;
/// Chunks buffered between the reader thread and `recv`.
const QUEUE_CHUNKS: usize = 256;

/// A serial port as a link.
pub struct SerialLink {
    name: String,
    writer: Arc<Mutex<Box<dyn SerialPort>>>,
    incoming: tokio::sync::Mutex<Incoming>,
    stop: Arc<AtomicBool>,
}

struct Incoming {
    rx: mpsc::Receiver<io::Result<Vec<u8>>>,
    /// Bytes of the last chunk that did not fit the caller's buffer.
    leftover: Vec<u8>,
}

impl std::fmt::Debug for SerialLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialLink")
            .field("name", &self.name)
            .finish()
    }
}

impl SerialLink {
    /// Opens `path` at `baud` (8N1, no flow control).
    pub fn open(path: &str, baud: u32) -> io::Result<Self> {
        let port = serialport::new(path, baud).timeout(READ_POLL).open()?;
        Self::from_port(port, path.to_owned())
    }

    /// Wraps an opened port (e.g. one end of a pseudo-terminal pair in tests). `name` is for messages.
    pub fn from_port(mut port: Box<dyn SerialPort>, name: String) -> io::Result<Self> {
        port.set_timeout(READ_POLL)?;
        let mut reader = port.try_clone()?;
        let (tx, rx) = mpsc::channel(QUEUE_CHUNKS);
        let stop = Arc::new(AtomicBool::new(false));
        let stop_reader = Arc::clone(&stop);
        std::thread::Builder::new()
            .name(format!("serial-rx {name}"))
            .spawn(move || read_loop(reader.as_mut(), &tx, &stop_reader))?;
        Ok(Self {
            name,
            writer: Arc::new(Mutex::new(port)),
            incoming: tokio::sync::Mutex::new(Incoming {
                rx,
                leftover: Vec::new(),
            }),
            stop,
        })
    }

    /// The port's name (device path).
    pub fn name(&self) -> &str {
        &self.name
    }
}

/// The reader thread: port → channel until the link is dropped or the port fails.
fn read_loop(port: &mut dyn SerialPort, tx: &mpsc::Sender<io::Result<Vec<u8>>>, stop: &AtomicBool) {
    let mut buf = vec![0u8; READ_CHUNK];
    while !stop.load(Ordering::Relaxed) {
        match port.read(&mut buf) {
            Ok(0) => std::thread::sleep(READ_POLL),
            Ok(n) => {
                if tx.blocking_send(Ok(buf[..n].to_vec())).is_err() {
                    return;
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::TimedOut
                        | io::ErrorKind::Interrupted
                        | io::ErrorKind::WouldBlock
                ) => {}
            Err(e) => {
                let _ = tx.blocking_send(Err(e));
                return;
            }
        }
    }
}

impl Drop for SerialLink {
    fn drop(&mut self) {
        // The reader thread notices within one READ_POLL and exits.
        self.stop.store(true, Ordering::Relaxed);
    }
}

impl Link for SerialLink {
    fn send<'a>(&'a self, bytes: &'a [u8]) -> LinkFuture<'a, ()> {
        let writer = Arc::clone(&self.writer);
        let bytes = bytes.to_vec();
        Box::pin(async move {
            tokio::task::spawn_blocking(move || {
                let mut port = writer
                    .lock()
                    .map_err(|_| io::Error::other("serial writer poisoned"))?;
                port.write_all(&bytes)?;
                port.flush()
            })
            .await
            .map_err(io::Error::other)?
        })
    }

    fn recv<'a>(&'a self, buf: &'a mut [u8]) -> LinkFuture<'a, usize> {
        Box::pin(async move {
            let mut incoming = self.incoming.lock().await;
            if incoming.leftover.is_empty() {
                let chunk = incoming.rx.recv().await.ok_or_else(|| {
                    io::Error::new(io::ErrorKind::UnexpectedEof, "serial reader stopped")
                })??;
                incoming.leftover = chunk;
            }
            let len = incoming.leftover.len().min(buf.len());
            buf[..len].copy_from_slice(&incoming.leftover[..len]);
            incoming.leftover.drain(..len);
            Ok(len)
        })
    }
}
