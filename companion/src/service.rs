//! The live ground service: `run(config, link, shutdown)`.
//!
//! One tokio task owns the link, the carrier (signature checks), the [`IngestCore`] and the store
//! connection. Frames are received until the link goes quiet for a moment or a batch is full, the batch is
//! committed in one transaction, and only then is feedback (`Ack`/`Nack`) produced and sent — so a
//! `kill -9` at any moment loses nothing that was acknowledged. Feedback for a vehicle goes to the link peer
//! its last verified frame came from ([`Link::recv_from`] / [`Link::send_to`]), so several vehicles on one
//! listening UDP port each get their own acknowledgements. A solve worker thread with its own
//! store connection (WAL lets it read while the ingest writes) re-solves a session when it has new
//! keyframes, at most every `solve_interval`, and hands the results to a [`SolutionSink`] (the binary's
//! terminal table and `NAMED_VALUE_FLOAT` readout).

use std::collections::BTreeMap;
use std::future::Future;
use std::path::PathBuf;
use std::sync::mpsc as std_mpsc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use sagscope_protocol::carrier::dialect::TUNNEL_DATA;
use sagscope_protocol::carrier::{
    Carrier, CarrierConfig, CarrierStats, MavMessage, SAGSCOPE_PAYLOAD_TYPE,
};
use sagscope_protocol::link::{Link, LinkPeer, MAX_LINK_CHUNK};
use sagscope_protocol::reliability::ReceiverConfig;
use tokio::sync::mpsc;
use tokio::time::Instant;

use crate::ingest::capture::{CaptureError, CaptureWriter, frame_len};
use crate::ingest::solver::{SessionSolution, SurveySolver, solve_session};
use crate::ingest::{IngestCore, IngestCounters, SenderId};
use crate::store::{Durability, SessionId, Store, StoreError};

/// Settings of [`run`].
#[derive(Debug, Clone)]
pub struct ServiceConfig {
    /// The ground's MAVLink identity and signing key.
    pub carrier: CarrierConfig,
    pub receiver: ReceiverConfig,
    /// The SQLite database (WAL).
    pub db_path: PathBuf,
    pub durability: Durability,
    /// Commit when this many messages are queued...
    pub batch_max_messages: usize,
    /// ... or when the link has been quiet this long with messages queued.
    pub batch_max_delay: Duration,
    /// How often feedback is polled and sent.
    pub feedback_tick: Duration,
    /// Shortest time between two solves of a session.
    pub solve_interval: Duration,
    /// Record every received frame to this tlog-style capture file.
    pub capture: Option<PathBuf>,
}

impl ServiceConfig {
    /// Defaults around a carrier configuration and a database path.
    pub fn new(carrier: CarrierConfig, db_path: PathBuf) -> Self {
        Self {
            carrier,
            receiver: ReceiverConfig::default(),
            db_path,
            durability: Durability::Full,
            batch_max_messages: 256,
            batch_max_delay: Duration::from_millis(5),
            feedback_tick: Duration::from_millis(20),
            solve_interval: Duration::from_secs(2),
            capture: None,
        }
    }
}

/// Failures that stop the service.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error("store: {0}")]
    Store(#[from] StoreError),
    #[error("capture: {0}")]
    Capture(#[from] CaptureError),
    #[error("link: {0}")]
    Link(#[from] std::io::Error),
    #[error("solve worker panicked")]
    Worker,
}

/// What the service did, returned at shutdown.
#[derive(Debug, Clone, Default)]
pub struct ServiceReport {
    pub ingest: IngestCounters,
    pub carrier: CarrierStats,
    /// Frames that were not sagscope TUNNEL payloads (heartbeats, other payload types).
    pub foreign_messages: u64,
    /// Feedback or readout frames that could not be sent.
    pub send_failures: u64,
    /// Solutions published.
    pub solutions: Vec<SessionSolution>,
    /// Solve failures (the session is retried on its next update).
    pub solve_failures: u64,
}

/// Receives `link` until `shutdown` completes. With a `solver`, sessions are re-solved as keyframes arrive
/// and each solution goes to `sink` (the terminal table and GCS readout of the binary; logged without).
pub async fn run<L, F>(
    config: ServiceConfig,
    link: L,
    solver: Option<Box<dyn SurveySolver>>,
    mut sink: Option<Box<dyn SolutionSink>>,
    shutdown: F,
) -> Result<ServiceReport, ServiceError>
where
    L: Link,
    F: Future<Output = ()>,
{
    let mut store = Store::open(&config.db_path, config.durability)?;
    let mut carrier = Carrier::new(config.carrier.clone());
    let mut core = IngestCore::new(config.receiver);
    let mut capture = match &config.capture {
        Some(path) => Some(CaptureWriter::create(path)?),
        None => None,
    };
    let mut report = ServiceReport::default();
    let (solved_tx, mut solved_rx) = mpsc::unbounded_channel::<WorkerEvent>();
    let worker = match solver {
        Some(solver) => Some(SolveWorker::start(
            config.db_path.clone(),
            config.durability,
            config.solve_interval,
            solver,
            solved_tx,
        )),
        None => None,
    };

    let start = Instant::now();
    let mut buf = vec![0u8; MAX_LINK_CHUNK];
    let mut feedback = tokio::time::interval(config.feedback_tick);
    feedback.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut quiet_deadline: Option<Instant> = None;
    // Where each sender's feedback goes: the peer of its last verified frame.
    let mut peers: BTreeMap<SenderId, LinkPeer> = BTreeMap::new();
    tokio::pin!(shutdown);

    loop {
        let quiet = async {
            match quiet_deadline {
                Some(t) => tokio::time::sleep_until(t).await,
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            biased;
            () = &mut shutdown => break,
            received = link.recv_from(&mut buf) => {
                let (len, peer) = received?;
                let chunk = &buf[..len];
                let now_us = elapsed_us(start);
                let unix_ms = unix_now_ms();
                if let Some(writer) = capture.as_mut() {
                    record_chunk(writer, chunk, unix_ms)?;
                }
                carrier.push_bytes(chunk);
                while let Some(incoming) = carrier.next_message() {
                    match incoming.sagscope_datagram() {
                        Some(datagram) => {
                            let sender = SenderId {
                                system_id: incoming.system_id,
                                component_id: incoming.component_id,
                            };
                            peers.insert(sender, peer);
                            core.handle_datagram(sender, datagram, now_us, unix_ms);
                        }
                        None => report.foreign_messages += 1,
                    }
                }
                if core.pending() >= config.batch_max_messages {
                    commit_and_notify(&mut core, &mut store, worker.as_ref());
                    quiet_deadline = None;
                } else if core.pending() > 0 {
                    quiet_deadline = Some(Instant::now() + config.batch_max_delay);
                }
            }
            () = quiet => {
                commit_and_notify(&mut core, &mut store, worker.as_ref());
                quiet_deadline = None;
                send_feedback(&mut core, &mut carrier, &link, &peers, start, &mut report).await;
            }
            _ = feedback.tick() => {
                commit_and_notify(&mut core, &mut store, worker.as_ref());
                quiet_deadline = None;
                if let Some(writer) = capture.as_mut() {
                    writer.flush()?;
                }
                send_feedback(&mut core, &mut carrier, &link, &peers, start, &mut report).await;
            }
            Some(event) = solved_rx.recv() => {
                handle_worker_event(event, sink.as_deref_mut(), &mut report);
            }
        }
    }

    // Shutdown: commit what is queued and acknowledge it, then let the worker finish its last solves.
    commit_and_notify(&mut core, &mut store, worker.as_ref());
    send_feedback(&mut core, &mut carrier, &link, &peers, start, &mut report).await;
    if let Some(writer) = capture.as_mut() {
        writer.flush()?;
    }
    if let Some(worker) = worker {
        worker.finish().await?;
        while let Ok(event) = solved_rx.try_recv() {
            handle_worker_event(event, sink.as_deref_mut(), &mut report);
        }
    }
    report.ingest = core.counters();
    report.carrier = carrier.stats();
    Ok(report)
}

fn elapsed_us(start: Instant) -> u64 {
    u64::try_from(start.elapsed().as_micros()).unwrap_or(u64::MAX)
}

/// Milliseconds since the Unix epoch (0 if the clock is before 1970).
pub fn unix_now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| i64::try_from(d.as_millis()).unwrap_or(i64::MAX))
        .unwrap_or(0)
}

/// Writes the MAVLink frames of a received chunk to the capture (a chunk that does not split into whole
/// frames is recorded up to the first damaged one).
fn record_chunk(
    writer: &mut CaptureWriter,
    chunk: &[u8],
    unix_ms: i64,
) -> Result<(), CaptureError> {
    let ts_us = u64::try_from(unix_ms).unwrap_or(0).saturating_mul(1000);
    let mut rest = chunk;
    while let Some(Ok(len)) = frame_len(rest) {
        let Some(frame) = rest.get(..len) else { break };
        writer.write(ts_us, frame)?;
        rest = &rest[len..];
    }
    Ok(())
}

fn commit_and_notify(core: &mut IngestCore, store: &mut Store, worker: Option<&SolveWorker>) {
    if core.pending() == 0 {
        return;
    }
    match core.commit(store) {
        Ok(outcome) => {
            if let Some(worker) = worker {
                for session in outcome.updated_sessions {
                    worker.notify(session);
                }
            }
        }
        Err(e) => tracing::error!("store commit failed, nothing of the batch acknowledged: {e}"),
    }
}

async fn send_feedback<L: Link>(
    core: &mut IngestCore,
    carrier: &mut Carrier,
    link: &L,
    peers: &BTreeMap<SenderId, LinkPeer>,
    start: Instant,
    report: &mut ServiceReport,
) {
    for (sender, datagram) in core.poll_feedback(elapsed_us(start)) {
        let mut tunnel = TUNNEL_DATA {
            payload_type: SAGSCOPE_PAYLOAD_TYPE,
            target_system: sender.system_id,
            target_component: sender.component_id,
            payload_length: datagram.len() as u8,
            payload: [0; 128],
        };
        tunnel.payload[..datagram.len()].copy_from_slice(&datagram);
        let sent = match carrier.encode(&MavMessage::TUNNEL(tunnel)) {
            Ok(frame) => {
                let peer = peers.get(&sender).copied().unwrap_or_default();
                link.send_to(peer, &frame).await.is_ok()
            }
            Err(_) => false,
        };
        if !sent {
            report.send_failures += 1;
        }
    }
}

fn handle_worker_event(
    event: WorkerEvent,
    sink: Option<&mut (dyn SolutionSink + 'static)>,
    report: &mut ServiceReport,
) {
    match event {
        WorkerEvent::Solved(solution) => {
            match sink {
                Some(sink) => sink.publish(&solution),
                None => tracing::info!(
                    session = solution.session.key.session_uid,
                    system_id = solution.session.key.system_id,
                    keyframes = solution.n_keyframes,
                    spans = solution.outcome.spans.len(),
                    "solved"
                ),
            }
            report.solutions.push(*solution);
        }
        WorkerEvent::Failed(message) => {
            tracing::warn!("solve failed: {message}");
            report.solve_failures += 1;
        }
    }
}

/// Where solutions go as they are made (terminal table, GCS readout, tests).
pub trait SolutionSink: Send {
    fn publish(&mut self, solution: &SessionSolution);
}

enum WorkerEvent {
    Solved(Box<SessionSolution>),
    Failed(String),
}

/// The solve worker thread: own store connection, debounced per session.
struct SolveWorker {
    tx: std_mpsc::Sender<SessionId>,
    handle: std::thread::JoinHandle<()>,
}

impl SolveWorker {
    fn start(
        db_path: PathBuf,
        durability: Durability,
        interval: Duration,
        mut solver: Box<dyn SurveySolver>,
        out: mpsc::UnboundedSender<WorkerEvent>,
    ) -> Self {
        let (tx, rx) = std_mpsc::channel::<SessionId>();
        let handle = std::thread::spawn(move || {
            let mut store = match Store::open(&db_path, durability) {
                Ok(store) => store,
                Err(e) => {
                    let _ = out.send(WorkerEvent::Failed(format!("solve worker store: {e}")));
                    return;
                }
            };
            let mut dirty = std::collections::BTreeSet::new();
            let mut last_solve: Option<std::time::Instant> = None;
            let mut open = true;
            while open || !dirty.is_empty() {
                let wait = match last_solve {
                    Some(t) if !dirty.is_empty() => interval.saturating_sub(t.elapsed()),
                    _ if !dirty.is_empty() => Duration::ZERO,
                    _ => Duration::from_secs(3600),
                };
                if open {
                    match rx.recv_timeout(wait) {
                        Ok(session) => {
                            dirty.insert(session);
                            continue;
                        }
                        Err(std_mpsc::RecvTimeoutError::Timeout) => {}
                        Err(std_mpsc::RecvTimeoutError::Disconnected) => open = false,
                    }
                }
                if dirty.is_empty() {
                    continue;
                }
                if open && last_solve.is_some_and(|t| t.elapsed() < interval) {
                    continue;
                }
                for session in std::mem::take(&mut dirty) {
                    let event =
                        match solve_session(&mut store, session, solver.as_mut(), unix_now_ms()) {
                            Ok(solution) => WorkerEvent::Solved(Box::new(solution)),
                            Err(e) => WorkerEvent::Failed(e.to_string()),
                        };
                    let _ = out.send(event);
                }
                last_solve = Some(std::time::Instant::now());
            }
        });
        Self { tx, handle }
    }

    fn notify(&self, session: SessionId) {
        let _ = self.tx.send(session);
    }

    /// Closes the queue; the worker solves what is still dirty and exits.
    async fn finish(self) -> Result<(), ServiceError> {
        drop(self.tx);
        let handle = self.handle;
        tokio::task::spawn_blocking(move || handle.join())
            .await
            .map_err(|_| ServiceError::Worker)?
            .map_err(|_| ServiceError::Worker)
    }
}
