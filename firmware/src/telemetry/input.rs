//! Where telemetry comes from: a MAVLink connection read on its own thread, or any in-process
//! caller of [`SharedTelemetry::ingest`]. Both feed one [`SharedTelemetry`], which the
//! pipeline waits on (bounded) for the samples that bracket a frame's capture time.

use super::buffer::{BufferConfig, PushOutcome, TelemetryBuffer};
use super::sample::{Sample, SampleError, decode};
use mavlink::dialects::common::{HEARTBEAT_DATA, MavAutopilot, MavMessage, MavState, MavType};
use mavlink::error::MessageReadError;
use mavlink::{Connectable, ConnectionAddress, MavConnection, MavHeader};
use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Counters of the telemetry input (on top of the buffer's [`super::TelemetryStats`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TelemetryCounters {
    /// Messages decoded into samples.
    pub samples: u64,
    /// Messages of types the pipeline does not use.
    pub unused: u64,
    /// Messages rejected for a NaN / sentinel / out-of-range field.
    pub invalid_fields: u64,
    /// Bytes on the wire that did not parse as MAVLink (bad CRC, unknown id, truncated).
    pub parse_errors: u64,
    /// Transport errors (serial unplugged, socket error).
    pub io_errors: u64,
    /// Reconnection attempts after a transport error.
    pub reconnects: u64,
}

#[derive(Debug)]
struct State {
    buffer: TelemetryBuffer,
    counters: TelemetryCounters,
    last_sample_at: Option<Instant>,
}

/// The telemetry buffer shared between the reader thread and the pipeline.
#[derive(Clone, Debug)]
pub struct SharedTelemetry {
    inner: Arc<(Mutex<State>, Condvar)>,
}

impl SharedTelemetry {
    /// An empty shared buffer.
    pub fn new(config: BufferConfig) -> Self {
        Self {
            inner: Arc::new((
                Mutex::new(State {
                    buffer: TelemetryBuffer::new(config),
                    counters: TelemetryCounters::default(),
                    last_sample_at: None,
                }),
                Condvar::new(),
            )),
        }
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic elsewhere while holding the lock leaves consistent data (every update is a
        // single push); keep going rather than propagating the poison.
        self.inner.0.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Decode, check and store one MAVLink message; wakes waiters when a sample was stored.
    pub fn ingest(&self, msg: &MavMessage) -> Result<PushOutcome, SampleError> {
        let decoded = decode(msg);
        let mut state = self.lock();
        match decoded {
            Ok(sample) => {
                state.counters.samples += 1;
                state.last_sample_at = Some(Instant::now());
                let outcome = state.buffer.push(sample);
                drop(state);
                if !matches!(sample, Sample::Clock(_)) {
                    self.inner.1.notify_all();
                }
                Ok(outcome)
            }
            Err(e) => {
                match e {
                    SampleError::Unused { .. } => state.counters.unused += 1,
                    SampleError::InvalidField { message, field } => {
                        state.counters.invalid_fields += 1;
                        tracing::debug!(message, field, "telemetry field rejected");
                    }
                }
                Err(e)
            }
        }
    }

    /// Count a MAVLink parse error.
    pub fn note_parse_error(&self) {
        self.lock().counters.parse_errors += 1;
    }

    fn note_io_error(&self, reconnect: bool) {
        let mut s = self.lock();
        s.counters.io_errors += 1;
        s.counters.reconnects += u64::from(reconnect);
    }

    /// Counters so far.
    pub fn counters(&self) -> TelemetryCounters {
        self.lock().counters
    }

    /// Run `f` on the buffer.
    pub fn with_buffer<R>(&self, f: impl FnOnce(&TelemetryBuffer) -> R) -> R {
        f(&self.lock().buffer)
    }

    /// Time since the last stored sample (`None` before the first).
    pub fn silence(&self) -> Option<Duration> {
        self.lock().last_sample_at.map(|t| t.elapsed())
    }

    /// Call `f` on the buffer until it returns `Ok`, or returns an error for which `retry`
    /// is false, or `deadline` passes (then the last error is returned). Waits on new samples
    /// in between, so no CPU is burnt while telemetry catches up.
    pub fn wait_for<R, E: Copy>(
        &self,
        deadline: Instant,
        mut f: impl FnMut(&TelemetryBuffer) -> Result<R, E>,
        retry: impl Fn(&E) -> bool,
    ) -> Result<R, E> {
        let mut state = self.lock();
        loop {
            match f(&state.buffer) {
                Ok(r) => return Ok(r),
                Err(e) => {
                    let now = Instant::now();
                    if !retry(&e) || now >= deadline {
                        return Err(e);
                    }
                    let (s, _) = self
                        .inner
                        .1
                        .wait_timeout(state, deadline - now)
                        .unwrap_or_else(|e| e.into_inner());
                    state = s;
                }
            }
        }
    }
}

/// Errors opening a telemetry connection.
#[derive(Debug, thiserror::Error)]
pub enum TelemetryInputError {
    /// The address is not `udpin:HOST:PORT`, `udpout:HOST:PORT`, `tcpout:…` or `serial:DEV:BAUD`.
    #[error("bad telemetry address {address:?}: {source}")]
    Address {
        /// As given.
        address: String,
        /// Parser message.
        source: io::Error,
    },
    /// The connection could not be opened.
    #[error("cannot open telemetry connection {address:?}: {source}")]
    Open {
        /// As given.
        address: String,
        /// OS error.
        source: io::Error,
    },
}

fn open(address: &str) -> Result<mavlink::Connection<MavMessage>, TelemetryInputError> {
    let parsed = ConnectionAddress::parse_address(address).map_err(|source| {
        TelemetryInputError::Address {
            address: address.to_string(),
            source,
        }
    })?;
    let parsed = match parsed {
        ConnectionAddress::Udp(udp) => {
            ConnectionAddress::Udp(udp.read_timeout(Duration::from_millis(50)))
        }
        other => other,
    };
    let mut conn = parsed
        .connect::<MavMessage>()
        .map_err(|source| TelemetryInputError::Open {
            address: address.to_string(),
            source,
        })?;
    conn.set_protocol_version(mavlink::MavlinkVersion::V2);
    conn.set_allow_recv_any_version(true);
    Ok(conn)
}

/// Open `address` (MAVLink connection string) and read it on a new thread into `shared` until
/// `shutdown` is set. A heartbeat (onboard controller) goes out once a second so a `udpout:`
/// peer learns where to send. Transport errors are counted and the connection reopened.
pub fn spawn_mavlink_reader(
    address: &str,
    shared: SharedTelemetry,
    shutdown: Arc<AtomicBool>,
    system_id: u8,
    component_id: u8,
) -> Result<JoinHandle<()>, TelemetryInputError> {
    let conn = open(address)?;
    let address = address.to_string();
    let is_serial = address.starts_with("serial:");
    std::thread::Builder::new()
        .name("telemetry".into())
        .spawn(move || {
            reader_loop(
                conn,
                &address,
                is_serial,
                &shared,
                &shutdown,
                system_id,
                component_id,
            )
        })
        .map_err(|source| TelemetryInputError::Open {
            address: "thread".into(),
            source,
        })
}

fn reader_loop(
    mut conn: mavlink::Connection<MavMessage>,
    address: &str,
    is_serial: bool,
    shared: &SharedTelemetry,
    shutdown: &AtomicBool,
    system_id: u8,
    component_id: u8,
) {
    let mut last_heartbeat: Option<Instant> = None;
    let header = MavHeader {
        system_id: system_id.into(),
        component_id,
        sequence: 0,
    };
    while !shutdown.load(Ordering::Relaxed) {
        if last_heartbeat.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
            let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: 0,
                mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
                autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
                base_mode: mavlink::dialects::common::MavModeFlag::empty(),
                system_status: MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            });
            // Nothing to do on failure: a udpin peer may not be known yet.
            let _ = conn.send(&header, &hb);
            last_heartbeat = Some(Instant::now());
        }
        let received = if is_serial {
            conn.try_recv()
        } else {
            conn.recv()
        };
        match received {
            Ok((_, msg)) => {
                let _ = shared.ingest(&msg);
            }
            Err(MessageReadError::Io(e))
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                if is_serial {
                    std::thread::sleep(Duration::from_millis(2));
                }
            }
            Err(MessageReadError::Io(e)) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(MessageReadError::Parse(e)) => {
                tracing::debug!(error = %e, "telemetry parse error");
                shared.note_parse_error();
            }
            Err(MessageReadError::Io(e)) => {
                tracing::warn!(error = %e, address, "telemetry transport error; reopening");
                shared.note_io_error(true);
                std::thread::sleep(Duration::from_millis(200));
                match open(address) {
                    Ok(c) => conn = c,
                    Err(e) => tracing::warn!(error = %e, "telemetry reopen failed"),
                }
            }
        }
    }
}
