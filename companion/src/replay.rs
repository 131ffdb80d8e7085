//! `sagscope-ground replay`: re-solve a recorded survey offline, from the ground database or from a raw
//! MAVLink capture (tlog style). A capture goes through exactly the live ingest path (carrier signature
//! checks, reliability receiver, decode, batched commits) into a fresh database, so replaying the capture of
//! a live session reproduces the live store and hence its solutions.

use std::path::Path;

use sagscope_protocol::carrier::{Carrier, CarrierConfig, CarrierStats};
use sagscope_protocol::reliability::ReceiverConfig;

use crate::ingest::capture::{CaptureError, CaptureReader, read_capture_file};
use crate::ingest::solver::{SessionSolution, SolveSessionError, SurveySolver, solve_session};
use crate::ingest::{IngestCore, IngestCounters, SenderId};
use crate::store::{Durability, Store, StoreError};

/// The first 16 bytes of every SQLite database file.
const SQLITE_MAGIC: &[u8; 16] = b"SQLite format 3\0";

/// Why a replay failed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("store: {0}")]
    Store(#[from] StoreError),
    #[error("capture: {0}")]
    Capture(#[from] CaptureError),
    #[error("solve: {0}")]
    Solve(#[from] SolveSessionError),
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
}

/// What kind of recording a replay input is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputKind {
    Database,
    Capture,
}

/// Looks at the first bytes of `path`.
pub fn input_kind(path: &Path) -> Result<InputKind, ReplayError> {
    use std::io::Read;
    let mut head = [0u8; 16];
    let mut file = std::fs::File::open(path).map_err(|source| ReplayError::Io {
        path: path.display().to_string(),
        source,
    })?;
    let n = file.read(&mut head).map_err(|source| ReplayError::Io {
        path: path.display().to_string(),
        source,
    })?;
    Ok(if n == 16 && &head == SQLITE_MAGIC {
        InputKind::Database
    } else {
        InputKind::Capture
    })
}

/// Counters of a capture ingest.
#[derive(Debug, Clone, Default)]
pub struct CaptureIngest {
    pub records: u64,
    pub ingest: IngestCounters,
    pub carrier: CarrierStats,
    /// The capture ended in a damaged record (what came before it was ingested).
    pub damaged_tail: Option<String>,
}

/// Feeds a capture through the live ingest path into `store`, committing every `batch` messages.
pub fn ingest_capture(
    bytes: &[u8],
    carrier: CarrierConfig,
    receiver: ReceiverConfig,
    batch: usize,
    store: &mut Store,
) -> Result<CaptureIngest, ReplayError> {
    let mut carrier = Carrier::new(carrier);
    let mut core = IngestCore::new(receiver);
    let mut out = CaptureIngest::default();
    let mut first_ts: Option<u64> = None;
    for record in CaptureReader::new(bytes) {
        let record = match record {
            Ok(r) => r,
            Err(e) => {
                out.damaged_tail = Some(e.to_string());
                break;
            }
        };
        out.records += 1;
        let t0 = *first_ts.get_or_insert(record.timestamp_us);
        let now_us = record.timestamp_us.saturating_sub(t0);
        let unix_ms = i64::try_from(record.timestamp_us / 1000).unwrap_or(i64::MAX);
        carrier.push_bytes(record.frame);
        while let Some(incoming) = carrier.next_message() {
            if let Some(datagram) = incoming.sagscope_datagram() {
                let sender = SenderId {
                    system_id: incoming.system_id,
                    component_id: incoming.component_id,
                };
                core.handle_datagram(sender, datagram, now_us, unix_ms);
            }
        }
        if core.pending() >= batch.max(1) {
            core.commit(store)?;
        }
    }
    core.commit(store)?;
    out.ingest = core.counters();
    out.carrier = carrier.stats();
    Ok(out)
}

/// Result of [`replay`].
#[derive(Debug, Clone)]
pub struct ReplayOutcome {
    pub kind: InputKind,
    /// Present when the input was a capture.
    pub capture: Option<CaptureIngest>,
    /// One solution per session, in session order.
    pub solutions: Vec<SessionSolution>,
    /// Sessions whose solve failed, with the reason.
    pub failures: Vec<String>,
}

/// Replays `input` (database or capture). A capture is ingested into a fresh database at `db_out`
/// (replacing it); a database is opened in place and its new solutions are appended to it. Every session
/// is then solved once with `solver`.
pub fn replay(
    input: &Path,
    db_out: &Path,
    carrier: CarrierConfig,
    solver: &mut dyn SurveySolver,
    now_unix_ms: i64,
) -> Result<ReplayOutcome, ReplayError> {
    let kind = input_kind(input)?;
    let (mut store, capture) = match kind {
        InputKind::Database => (Store::open(input, Durability::Normal)?, None),
        InputKind::Capture => {
            let bytes = read_capture_file(input)?;
            for suffix in ["", "-wal", "-shm"] {
                let mut p = db_out.as_os_str().to_owned();
                p.push(suffix);
                let _ = std::fs::remove_file(std::path::PathBuf::from(p));
            }
            let mut store = Store::open(db_out, Durability::Normal)?;
            let stats =
                ingest_capture(&bytes, carrier, ReceiverConfig::default(), 256, &mut store)?;
            (store, Some(stats))
        }
    };
    let mut solutions = Vec::new();
    let mut failures = Vec::new();
    for session in store.sessions()? {
        match solve_session(&mut store, session.id, solver, now_unix_ms) {
            Ok(solution) => solutions.push(solution),
            Err(SolveSessionError::Solver { session, source }) => {
                failures.push(format!("session {session}: {source}"));
            }
            Err(e) => return Err(e.into()),
        }
    }
    Ok(ReplayOutcome {
        kind,
        capture,
        solutions,
        failures,
    })
}
