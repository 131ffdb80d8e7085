//! `NAMED_VALUE_FLOAT` sag messages to a GCS over UDP (MAVLink 2, common dialect, unsigned: a GCS endpoint is
//! a display, and QGroundControl / Mission Planner accept unsigned traffic by default).
//!
//! Names: `SAG_S03` for span 3 (single phase), `SAG_S03L` with a phase label (the label's first
//! alphanumeric characters, up to the 10-byte limit of the field). The value is the reported sag in metres;
//! `time_boot_ms` counts from the sender's creation.

use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::Instant;

use mavlink::dialects::common::{MavMessage, NAMED_VALUE_FLOAT_DATA};
use mavlink::{MavHeader, write_v2_msg};

/// Why the GCS link failed.
#[derive(Debug, thiserror::Error)]
pub enum GcsError {
    /// The endpoint is not `udpout:HOST:PORT` (or `HOST:PORT`).
    #[error("bad GCS endpoint {endpoint:?}: want udpout:HOST:PORT")]
    Endpoint {
        /// What was given.
        endpoint: String,
    },
    /// Socket creation or sending failed.
    #[error("GCS socket: {0}")]
    Io(#[from] std::io::Error),
    /// The message could not be encoded.
    #[error("encoding NAMED_VALUE_FLOAT: {0}")]
    Encode(String),
}

/// The `NAMED_VALUE_FLOAT` name for a span (1-based) and optional phase label.
pub fn sag_value_name(span: u32, phase: Option<&str>) -> String {
    let mut name = format!("SAG_S{:02}", span.min(9999));
    if let Some(p) = phase {
        for c in p.chars().filter(char::is_ascii_alphanumeric) {
            if name.len() >= 10 {
                break;
            }
            name.push(c.to_ascii_uppercase());
        }
    }
    name.truncate(10);
    name
}

/// Encode one MAVLink 2 `NAMED_VALUE_FLOAT` frame.
pub fn encode_named_value_float(
    header: MavHeader,
    time_boot_ms: u32,
    name: &str,
    value: f32,
) -> Result<Vec<u8>, GcsError> {
    let msg = MavMessage::NAMED_VALUE_FLOAT(NAMED_VALUE_FLOAT_DATA {
        time_boot_ms,
        value,
        name: name.into(),
    });
    let mut buf = Vec::with_capacity(40);
    write_v2_msg(&mut buf, header, &msg).map_err(|e| GcsError::Encode(format!("{e:?}")))?;
    Ok(buf)
}

/// Sends sag values to one GCS endpoint.
#[derive(Debug)]
pub struct GcsSender {
    socket: UdpSocket,
    target: SocketAddr,
    system_id: u8,
    component_id: u8,
    sequence: u8,
    start: Instant,
    /// Messages sent.
    pub sent: u64,
}

impl GcsSender {
    /// Open a sender to `endpoint` (`udpout:HOST:PORT` or `HOST:PORT`) with the given MAVLink ids (e.g. the
    /// vehicle's system id, so the GCS lists the values under the vehicle, and component 191, onboard computer).
    pub fn connect(endpoint: &str, system_id: u8, component_id: u8) -> Result<Self, GcsError> {
        let addr = endpoint.strip_prefix("udpout:").unwrap_or(endpoint);
        let target = addr
            .to_socket_addrs()
            .ok()
            .and_then(|mut a| a.next())
            .ok_or_else(|| GcsError::Endpoint {
                endpoint: endpoint.to_owned(),
            })?;
        let bind: SocketAddr = if target.is_ipv4() {
            "0.0.0.0:0".parse().map_err(|_| GcsError::Endpoint {
                endpoint: endpoint.to_owned(),
            })?
        } else {
            "[::]:0".parse().map_err(|_| GcsError::Endpoint {
                endpoint: endpoint.to_owned(),
            })?
        };
        let socket = UdpSocket::bind(bind)?;
        socket.set_nonblocking(true)?;
        Ok(Self {
            socket,
            target,
            system_id,
            component_id,
            sequence: 0,
            start: Instant::now(),
            sent: 0,
        })
    }

    /// The endpoint messages go to.
    pub fn target(&self) -> SocketAddr {
        self.target
    }

    /// Send one named value. A full socket buffer (`WouldBlock`) drops the message silently: the next update
    /// replaces it.
    pub fn send_value(&mut self, name: &str, value: f32) -> Result<(), GcsError> {
        let header = MavHeader {
            system_id: u32::from(self.system_id),
            component_id: self.component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        let ms = u32::try_from(self.start.elapsed().as_millis()).unwrap_or(u32::MAX);
        let frame = encode_named_value_float(header, ms, name, value)?;
        match self.socket.send_to(&frame, self.target) {
            Ok(_) => {
                self.sent += 1;
                Ok(())
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => Ok(()),
            Err(e) => Err(e.into()),
        }
    }

    /// Send the sag of a span (and phase, when the line has several).
    pub fn send_sag(&mut self, span: u32, phase: Option<&str>, sag_m: f64) -> Result<(), GcsError> {
        if !sag_m.is_finite() {
            return Ok(());
        }
        self.send_value(&sag_value_name(span, phase), sag_m as f32)
    }
}
