//! The sans-IO heart of the ground ingest: TUNNEL payloads in, batched store commits, feedback out.
//!
//! One protocol [`Receiver`] per sender (MAVLink system and component id) reassembles, de-duplicates and
//! tracks gaps. Delivered messages are decoded and queued; [`IngestCore::commit`] writes the queue to the
//! store in one transaction. Feedback (`Ack`/`Nack`) is only handed out by [`IngestCore::poll_feedback`]
//! when nothing is queued, so an acknowledgement never covers a message that is not committed. If a
//! commit fails, the senders whose messages were in it get a fresh receiver (which forgets what it had
//! marked as received); the vehicle still holds those messages unacknowledged and re-sends them.

use std::collections::BTreeMap;

use sagscope_protocol::fragment::Datagram;
use sagscope_protocol::reliability::{Receiver, ReceiverConfig};

use super::decode::{decode_message, with_epoch};
use crate::store::{BatchOutcome, IncomingPacket, PacketContent, Store, StoreError, StreamKey};

/// MAVLink identity of a sender (from the signed frame).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SenderId {
    pub system_id: u8,
    pub component_id: u8,
}

/// Counters of the ingest, all since start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct IngestCounters {
    /// TUNNEL payloads handed to a receiver.
    pub datagrams: u64,
    /// Datagrams a receiver refused (bad header, inconsistent fragment).
    pub bad_datagrams: u64,
    /// Messages delivered by the reliability layer (new, either channel).
    pub delivered: u64,
    /// Delivered messages that did not decode (stored raw as `invalid`).
    pub undecodable: u64,
    /// Delivered messages already in the store (e.g. after a ground restart).
    pub duplicates_in_store: u64,
    /// Messages committed as new rows.
    pub committed: u64,
    /// Store commits.
    pub commits: u64,
    /// Failed store commits (their messages stay unacknowledged).
    pub commit_failures: u64,
    /// Feedback datagrams produced.
    pub feedback: u64,
}

/// Per-sender state.
struct SenderState {
    receiver: Receiver<16>,
}

/// The ingest state machine (no sockets, no clock of its own).
pub struct IngestCore {
    config: ReceiverConfig,
    senders: BTreeMap<SenderId, SenderState>,
    pending: Vec<IncomingPacket>,
    pending_senders: Vec<SenderId>,
    counters: IngestCounters,
}

impl std::fmt::Debug for IngestCore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IngestCore")
            .field("senders", &self.senders.keys().collect::<Vec<_>>())
            .field("pending", &self.pending.len())
            .field("counters", &self.counters)
            .finish()
    }
}

impl IngestCore {
    pub fn new(config: ReceiverConfig) -> Self {
        Self {
            config,
            senders: BTreeMap::new(),
            pending: Vec::new(),
            pending_senders: Vec::new(),
            counters: IngestCounters::default(),
        }
    }

    /// Counters so far.
    pub fn counters(&self) -> IngestCounters {
        self.counters
    }

    /// Senders seen so far.
    pub fn senders(&self) -> impl Iterator<Item = SenderId> + '_ {
        self.senders.keys().copied()
    }

    /// Messages delivered but not yet committed.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// Feeds one TUNNEL payload from `sender`, received at `now_us` (monotonic µs) / `now_unix_ms`.
    /// Returns whether it completed a new message (now queued for the next commit).
    pub fn handle_datagram(
        &mut self,
        sender: SenderId,
        datagram: &[u8],
        now_us: u64,
        now_unix_ms: i64,
    ) -> bool {
        self.counters.datagrams += 1;
        let config = self.config;
        let state = self.senders.entry(sender).or_insert_with(|| SenderState {
            receiver: Receiver::new(config),
        });
        let delivery = match state.receiver.handle_datagram(datagram, now_us) {
            Ok(Some(delivery)) => delivery,
            Ok(None) => return false,
            Err(_) => {
                self.counters.bad_datagrams += 1;
                return false;
            }
        };
        let key = delivery.key;
        let payload = delivery.bytes.to_vec();
        self.counters.delivered += 1;
        let content = match decode_message(&payload) {
            Ok((_, content)) => with_epoch(content, key.epoch),
            Err(_) => {
                self.counters.undecodable += 1;
                PacketContent::Invalid
            }
        };
        self.pending.push(IncomingPacket {
            stream: StreamKey {
                system_id: sender.system_id,
                component_id: sender.component_id,
                epoch: key.epoch,
            },
            reliable: key.reliable,
            seq: key.seq,
            received_unix_ms: now_unix_ms,
            payload,
            content,
        });
        if !self.pending_senders.contains(&sender) {
            self.pending_senders.push(sender);
        }
        true
    }

    /// Commits every queued message in one transaction. On error the queue is dropped and the senders
    /// concerned get fresh receivers, so nothing uncommitted is ever acknowledged.
    pub fn commit(&mut self, store: &mut Store) -> Result<BatchOutcome, StoreError> {
        if self.pending.is_empty() {
            return Ok(BatchOutcome::default());
        }
        let result = store.commit_batch(&self.pending);
        self.pending.clear();
        let senders = std::mem::take(&mut self.pending_senders);
        match result {
            Ok(outcome) => {
                self.counters.commits += 1;
                let new = outcome.n_inserted() as u64;
                self.counters.committed += new;
                self.counters.duplicates_in_store += outcome.inserted.len() as u64 - new;
                Ok(outcome)
            }
            Err(e) => {
                self.counters.commit_failures += 1;
                for sender in senders {
                    self.senders.insert(
                        sender,
                        SenderState {
                            receiver: Receiver::new(self.config),
                        },
                    );
                }
                Err(e)
            }
        }
    }

    /// Feedback datagrams due now, one sender after the other. Empty while messages are queued
    /// (commit first).
    pub fn poll_feedback(&mut self, now_us: u64) -> Vec<(SenderId, Datagram)> {
        let mut out = Vec::new();
        if !self.pending.is_empty() {
            return out;
        }
        for (&sender, state) in &mut self.senders {
            // At most an Ack and a Nack per sender per call.
            for _ in 0..2 {
                match state.receiver.poll_feedback(now_us) {
                    Some(d) => out.push((sender, d)),
                    None => break,
                }
            }
        }
        self.counters.feedback += out.len() as u64;
        out
    }

    /// The receiver statistics of one sender.
    pub fn receiver_stats(
        &self,
        sender: SenderId,
    ) -> Option<sagscope_protocol::reliability::ReceiverStats> {
        self.senders.get(&sender).map(|s| s.receiver.stats())
    }
}
