//! The uplink: packets → spool → the protocol's selective-repeat [`Sender`] → datagrams over a
//! [`DatagramLink`] (the signed MAVLink TUNNEL carrier, or a test double), with Ack/Nack from
//! the ground.
//!
//! Every reliable packet (SessionHeader, Keyframe) is appended to the crash-safe [`spool`]
//! before it is offered to the radio, and marked there when the ground acknowledges it, so
//! neither an outage nor a restart loses it: on start the spool's pending messages are queued
//! again (with new sequence numbers in the new epoch; the ground de-duplicates keyframes by
//! session and `frame_seq`). Messages wait in id order; at most [`IN_FLIGHT`] are in the
//! sender at once (so the sender never has to evict). Transmission is paced by a token bucket
//! (`max_datagrams_per_s`) so a slow radio is not flooded by retransmissions after an outage.

pub mod link;
pub mod mavlink_link;
pub mod spool;

pub use link::{DatagramLink, LinkError};
pub use mavlink_link::MavlinkLink;
pub use spool::{Spool, SpoolConfig, SpoolError, SpoolStats};

use sagscope_protocol::envelope::{self, MAX_PACKET_LEN};
use sagscope_protocol::packets::Packet;
use sagscope_protocol::reliability::{Sender, SenderConfig, SenderStats};
use std::collections::{HashMap, VecDeque};
use std::path::Path;

/// Reliable messages held by the sender at once (each holds up to `MAX_PACKET_LEN` bytes).
pub const IN_FLIGHT: usize = 64;

/// Uplink tuning.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UplinkConfig {
    /// Reliability timers.
    pub sender: SenderConfig,
    /// Spool limits.
    pub spool: SpoolConfig,
    /// Radio budget, datagrams per second (token bucket, burst of one second).
    pub max_datagrams_per_s: f64,
    /// Feedback datagrams read per poll at most.
    pub max_feedback_per_poll: usize,
}

impl Default for UplinkConfig {
    fn default() -> Self {
        Self {
            sender: SenderConfig::default(),
            spool: SpoolConfig::default(),
            max_datagrams_per_s: 200.0,
            max_feedback_per_poll: 64,
        }
    }
}

/// Counters of the uplink.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct UplinkStats {
    /// Reliable packets submitted.
    pub reliable_submitted: u64,
    /// Unreliable packets submitted.
    pub unreliable_submitted: u64,
    /// Packets that could not be encoded (a bug or out-of-range value), dropped.
    pub encode_errors: u64,
    /// Datagrams sent.
    pub datagrams_sent: u64,
    /// Datagrams the link refused to send (ground gone, socket error).
    pub send_errors: u64,
    /// Feedback datagrams that did not decode or were not feedback.
    pub bad_feedback: u64,
    /// Acks received.
    pub acks: u64,
    /// Nacks received.
    pub nacks: u64,
    /// Messages acknowledged end to end.
    pub delivered: u64,
    /// Link receive errors.
    pub recv_errors: u64,
}

/// The uplink engine (single-threaded; the pipeline runs it on a thread of its own).
pub struct Uplink<L: DatagramLink> {
    link: L,
    sender: Sender<IN_FLIGHT>,
    spool: Spool,
    waiting: VecDeque<u64>,
    in_flight: HashMap<u32, u64>,
    config: UplinkConfig,
    tokens: f64,
    last_refill_us: Option<u64>,
    stats: UplinkStats,
}

impl<L: DatagramLink> Uplink<L> {
    /// Open the spool in `spool_dir` and queue whatever it still holds.
    pub fn open(link: L, spool_dir: &Path, config: UplinkConfig) -> Result<Self, SpoolError> {
        let spool = Spool::open(spool_dir, config.spool)?;
        let waiting: VecDeque<u64> = spool.pending().map(|(id, _)| id).collect();
        if !waiting.is_empty() {
            tracing::info!(
                pending = waiting.len(),
                epoch = spool.epoch(),
                "uplink: replaying spooled messages"
            );
        }
        Ok(Self {
            link,
            sender: Sender::new(spool.epoch(), config.sender),
            spool,
            waiting,
            in_flight: HashMap::new(),
            tokens: config.max_datagrams_per_s.max(1.0),
            last_refill_us: None,
            config,
            stats: UplinkStats::default(),
        })
    }

    /// The reliability epoch of this run.
    pub fn epoch(&self) -> u16 {
        self.sender.epoch()
    }

    /// Counters.
    pub fn stats(&self) -> UplinkStats {
        self.stats
    }

    /// The sender's counters.
    pub fn sender_stats(&self) -> SenderStats {
        self.sender.stats()
    }

    /// The spool's counters.
    pub fn spool_stats(&self) -> SpoolStats {
        self.spool.stats()
    }

    /// Unacknowledged reliable messages (in the sender or waiting for it).
    pub fn unacked(&self) -> usize {
        self.spool.pending_len()
    }

    /// Messages in the sender.
    pub fn in_flight(&self) -> usize {
        self.in_flight.len()
    }

    /// Messages waiting for room in the sender (spooled).
    pub fn waiting(&self) -> usize {
        self.waiting.len()
    }

    /// The link, e.g. for its counters.
    pub fn link(&self) -> &L {
        &self.link
    }

    fn encode(&mut self, packet: &Packet) -> Option<Vec<u8>> {
        let mut buf = [0u8; MAX_PACKET_LEN];
        match envelope::encode(packet, &mut buf) {
            Ok(bytes) => Some(bytes.to_vec()),
            Err(e) => {
                self.stats.encode_errors += 1;
                tracing::warn!(error = %e, kind = packet.kind(), "packet not encodable; dropped");
                None
            }
        }
    }

    /// Queue a packet for acknowledged delivery (spooled before this returns).
    pub fn submit_reliable(&mut self, packet: &Packet) -> bool {
        let Some(bytes) = self.encode(packet) else {
            return false;
        };
        let id = self.spool.append(&bytes);
        self.waiting.push_back(id);
        self.stats.reliable_submitted += 1;
        true
    }

    /// Queue a packet for a single best-effort transmission.
    pub fn submit_unreliable(&mut self, packet: &Packet) -> bool {
        let Some(bytes) = self.encode(packet) else {
            return false;
        };
        match self.sender.push_unreliable(&bytes) {
            Ok(()) => {
                self.stats.unreliable_submitted += 1;
                true
            }
            Err(_) => {
                self.stats.encode_errors += 1;
                false
            }
        }
    }

    /// Read feedback, admit waiting messages, transmit what the budget allows. `now_us` is any
    /// monotonic clock. Returns the number of datagrams sent.
    pub fn poll(&mut self, now_us: u64) -> usize {
        self.read_feedback(now_us);
        self.admit();
        self.transmit(now_us)
    }

    fn read_feedback(&mut self, now_us: u64) {
        for _ in 0..self.config.max_feedback_per_poll {
            let datagram = match self.link.try_recv() {
                Ok(Some(d)) => d,
                Ok(None) => break,
                Err(e) => {
                    self.stats.recv_errors += 1;
                    tracing::debug!(error = %e, "uplink receive error");
                    break;
                }
            };
            match self.sender.handle_feedback(&datagram, now_us) {
                Ok(Packet::Ack(ack)) => {
                    self.stats.acks += 1;
                    if ack.epoch == self.sender.epoch() {
                        let acked: Vec<u32> = self
                            .in_flight
                            .keys()
                            .copied()
                            .filter(|&seq| {
                                seq < ack.next_expected
                                    || ack.received.iter().any(|r| r.contains(seq))
                            })
                            .collect();
                        for seq in acked {
                            if let Some(id) = self.in_flight.remove(&seq) {
                                self.spool.ack(id);
                                self.stats.delivered += 1;
                            }
                        }
                    }
                }
                Ok(Packet::Nack(_)) => self.stats.nacks += 1,
                Ok(other) => {
                    self.stats.bad_feedback += 1;
                    tracing::debug!(kind = other.kind(), "unexpected packet from the ground");
                }
                Err(e) => {
                    self.stats.bad_feedback += 1;
                    tracing::debug!(error = %e, "bad feedback datagram");
                }
            }
        }
    }

    fn admit(&mut self) {
        while self.in_flight.len() < IN_FLIGHT {
            let Some(&id) = self.waiting.front() else {
                break;
            };
            self.waiting.pop_front();
            let Some(bytes) = self.spool.get(id).map(<[u8]>::to_vec) else {
                // Dropped from a full spool meanwhile.
                continue;
            };
            match self.sender.push(&bytes) {
                Ok(pushed) => {
                    self.in_flight.insert(pushed.seq, id);
                    if let Some(ev) = pushed.evicted {
                        // Cannot happen while admission keeps below IN_FLIGHT; requeue anyway.
                        if let Some(old) = self.in_flight.remove(&ev.seq) {
                            self.waiting.push_front(old);
                        }
                    }
                }
                Err(e) => {
                    self.stats.encode_errors += 1;
                    tracing::warn!(error = %e, id, "spooled message rejected by the sender; dropped");
                    self.spool.ack(id);
                }
            }
        }
    }

    fn transmit(&mut self, now_us: u64) -> usize {
        let rate = self.config.max_datagrams_per_s.max(1.0);
        if let Some(last) = self.last_refill_us {
            let dt_s = now_us.saturating_sub(last) as f64 * 1e-6;
            self.tokens = (self.tokens + dt_s * rate).min(rate);
        }
        self.last_refill_us = Some(now_us);
        let mut sent = 0;
        while self.tokens >= 1.0 {
            let Some(datagram) = self.sender.poll_transmit(now_us) else {
                break;
            };
            self.tokens -= 1.0;
            match self.link.send(&datagram) {
                Ok(()) => {
                    self.stats.datagrams_sent += 1;
                    sent += 1;
                }
                Err(e) => {
                    // The sender retransmits on its timer; nothing else to do.
                    self.stats.send_errors += 1;
                    tracing::trace!(error = %e, "datagram not sent");
                }
            }
        }
        sent
    }

    /// Flush the spool to disk (call on shutdown).
    pub fn sync(&mut self) {
        if let Err(e) = self.spool.sync() {
            tracing::warn!(error = %e, "spool sync failed");
        }
    }
}
