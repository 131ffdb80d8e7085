//! The sending half of the reliability layer (see [`crate::reliability`]).

use heapless::{Deque, Vec};

use crate::envelope::{self, DecodeError, MAX_PACKET_LEN};
use crate::fragment::{self, Datagram, DatagramHeader, MessageKey, ReassembleError};
use crate::packets::{Ack, Nack, Packet, Sync};

use super::RECEIVE_WINDOW;

/// Tuning of a [`Sender`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SenderConfig {
    /// Retransmit a message this long after its last transmission if still unacknowledged.
    pub rto_us: u64,
    /// Upper bound of the exponentially backed-off retransmit timeout.
    pub max_rto_us: u64,
    /// A Nack does not resend a message transmitted less than this long ago.
    pub nack_holdoff_us: u64,
    /// Period of the `Sync` packet.
    pub sync_interval_us: u64,
    /// Most sequence numbers in flight past the oldest unacknowledged one (≤ [`RECEIVE_WINDOW`]).
    pub window: u32,
}

impl Default for SenderConfig {
    fn default() -> Self {
        Self {
            rto_us: 1_500_000,
            max_rto_us: 12_000_000,
            nack_holdoff_us: 300_000,
            sync_interval_us: 1_000_000,
            window: RECEIVE_WINDOW,
        }
    }
}

/// A message handed back because the queue was full (spool it, send it again later).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Evicted {
    /// Sequence number it had (it will not be retransmitted under this number).
    pub seq: u32,
    /// The encoded packet.
    pub bytes: Vec<u8, MAX_PACKET_LEN>,
}

/// Result of [`Sender::push`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pushed {
    /// Sequence number assigned to the new message.
    pub seq: u32,
    /// The oldest unacknowledged message, if the queue had to make room for the new one.
    pub evicted: Option<Evicted>,
}

/// A message the sender cannot take.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PushError {
    /// Empty message.
    #[error("empty message")]
    Empty,
    /// Longer than [`MAX_PACKET_LEN`].
    #[error("message of {len} bytes exceeds {max}", max = MAX_PACKET_LEN)]
    TooLong {
        /// Length given.
        len: usize,
    },
}

/// A feedback datagram that could not be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FeedbackError {
    /// Bad datagram header.
    #[error("bad datagram: {0}")]
    Datagram(#[from] ReassembleError),
    /// Feedback arrives in single unreliable datagrams; this one is fragmented or reliable.
    #[error("feedback must be a single unreliable datagram")]
    NotSingle,
    /// The packet inside does not decode.
    #[error("bad packet: {0}")]
    Packet(#[from] DecodeError),
}

/// Counters of a [`Sender`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SenderStats {
    /// Messages accepted by [`Sender::push`].
    pub pushed: u64,
    /// Messages acknowledged and released.
    pub acked: u64,
    /// Messages handed back because the queue was full.
    pub evicted: u64,
    /// Datagrams handed out for transmission (all kinds).
    pub datagrams_sent: u64,
    /// Reliable messages transmitted again (timeout or Nack).
    pub retransmissions: u64,
    /// Feedback packets for another epoch, ignored.
    pub stale_feedback: u64,
    /// Unreliable messages dropped because their small queue was full.
    pub unreliable_dropped: u64,
}

struct Entry {
    seq: u32,
    len: usize,
    bytes: [u8; MAX_PACKET_LEN],
    /// Fragments still to transmit in the current (re)transmission, bit per fragment.
    pending: u8,
    last_sent_us: Option<u64>,
    transmissions: u32,
}

impl Entry {
    fn fragments(&self) -> u8 {
        fragment::fragment_count(self.len) as u8
    }

    fn all_fragments(&self) -> u8 {
        ((1u16 << self.fragments()) - 1) as u8
    }

    fn rto_us(&self, config: &SenderConfig) -> u64 {
        let doublings = self.transmissions.saturating_sub(1).min(16);
        config
            .rto_us
            .saturating_mul(1 << doublings)
            .min(config.max_rto_us)
    }
}

/// How many unreliable messages wait for transmission at most.
const UNRELIABLE_QUEUE: usize = 4;

/// Selective-repeat sender holding at most `N` unacknowledged messages.
pub struct Sender<const N: usize> {
    config: SenderConfig,
    epoch: u16,
    next_seq: u32,
    entries: [Option<Entry>; N],
    unreliable: Deque<(u32, Vec<u8, MAX_PACKET_LEN>), UNRELIABLE_QUEUE>,
    unreliable_fragment: u8,
    next_unreliable_seq: u32,
    last_sync_us: Option<u64>,
    stats: SenderStats,
}

impl<const N: usize> Sender<N> {
    /// A sender for a new epoch (pick a different epoch on every start).
    pub fn new(epoch: u16, config: SenderConfig) -> Self {
        const { assert!(N > 0, "a sender needs room for at least one message") };
        Self {
            config: SenderConfig {
                window: config.window.clamp(1, RECEIVE_WINDOW),
                ..config
            },
            epoch,
            next_seq: 0,
            entries: [const { None }; N],
            unreliable: Deque::new(),
            unreliable_fragment: 0,
            next_unreliable_seq: 0,
            last_sync_us: None,
            stats: SenderStats::default(),
        }
    }

    /// This sender's epoch.
    pub fn epoch(&self) -> u16 {
        self.epoch
    }

    /// Counters so far.
    pub fn stats(&self) -> SenderStats {
        self.stats
    }

    /// Unacknowledged messages held.
    pub fn in_flight(&self) -> usize {
        self.entries.iter().filter(|entry| entry.is_some()).count()
    }

    /// Whether everything pushed has been acknowledged (or handed back).
    pub fn is_idle(&self) -> bool {
        self.in_flight() == 0 && self.unreliable.is_empty()
    }

    /// Lowest sequence number still held, or the next one to be assigned.
    pub fn oldest_unacked(&self) -> u32 {
        self.entries
            .iter()
            .flatten()
            .map(|entry| entry.seq)
            .min()
            .unwrap_or(self.next_seq)
    }

    /// Queue an encoded packet for reliable delivery. If the queue is full, the oldest
    /// unacknowledged message is returned in [`Pushed::evicted`].
    pub fn push(&mut self, message: &[u8]) -> Result<Pushed, PushError> {
        if message.is_empty() {
            return Err(PushError::Empty);
        }
        if message.len() > MAX_PACKET_LEN {
            return Err(PushError::TooLong { len: message.len() });
        }
        let mut evicted = None;
        let slot = match self.entries.iter().position(Option::is_none) {
            Some(free) => free,
            None => {
                let oldest = self.oldest_index().unwrap_or(0);
                if let Some(entry) = self.entries[oldest].take() {
                    self.stats.evicted += 1;
                    evicted = Some(Evicted {
                        seq: entry.seq,
                        bytes: Vec::from_slice(&entry.bytes[..entry.len]).unwrap_or_default(),
                    });
                }
                oldest
            }
        };
        let seq = self.next_seq;
        self.next_seq = self.next_seq.wrapping_add(1);
        let mut bytes = [0u8; MAX_PACKET_LEN];
        bytes[..message.len()].copy_from_slice(message);
        let mut entry = Entry {
            seq,
            len: message.len(),
            bytes,
            pending: 0,
            last_sent_us: None,
            transmissions: 0,
        };
        entry.pending = entry.all_fragments();
        self.entries[slot] = Some(entry);
        self.stats.pushed += 1;
        Ok(Pushed { seq, evicted })
    }

    /// Queue an encoded packet for a single, unacknowledged transmission (e.g. `Status`).
    /// If the small unreliable queue is full, its oldest message is dropped (counted).
    pub fn push_unreliable(&mut self, message: &[u8]) -> Result<(), PushError> {
        if message.is_empty() {
            return Err(PushError::Empty);
        }
        let bytes =
            Vec::from_slice(message).map_err(|_| PushError::TooLong { len: message.len() })?;
        if self.unreliable.is_full() {
            self.unreliable.pop_front();
            self.unreliable_fragment = 0;
            self.stats.unreliable_dropped += 1;
        }
        let seq = self.next_unreliable_seq;
        self.next_unreliable_seq = self.next_unreliable_seq.wrapping_add(1);
        let _ = self.unreliable.push_back((seq, bytes));
        Ok(())
    }

    /// Next datagram to transmit now, if any. Call repeatedly until `None` (or until the radio's
    /// budget is spent); call again later for retransmissions.
    pub fn poll_transmit(&mut self, now_us: u64) -> Option<Datagram> {
        let datagram = self.next_datagram(now_us);
        if datagram.is_some() {
            self.stats.datagrams_sent += 1;
        }
        datagram
    }

    fn next_datagram(&mut self, now_us: u64) -> Option<Datagram> {
        let sync_due = self
            .last_sync_us
            .is_none_or(|last| now_us.saturating_sub(last) >= self.config.sync_interval_us);
        if sync_due {
            self.last_sync_us = Some(now_us);
            let sync = Packet::Sync(Sync {
                epoch: self.epoch,
                oldest_unacked: self.oldest_unacked(),
                next_seq: self.next_seq,
            });
            let mut buf = [0u8; 32];
            if let Ok(bytes) = envelope::encode(&sync, &mut buf) {
                let key = self.unreliable_key();
                if let Ok(datagram) = fragment::fragment(bytes, key, 0) {
                    return Some(datagram);
                }
            }
        }
        if let Some(datagram) = self.next_unreliable_fragment() {
            return Some(datagram);
        }
        self.next_reliable_fragment(now_us)
    }

    fn unreliable_key(&mut self) -> MessageKey {
        let seq = self.next_unreliable_seq;
        self.next_unreliable_seq = self.next_unreliable_seq.wrapping_add(1);
        MessageKey {
            reliable: false,
            epoch: self.epoch,
            seq,
        }
    }

    fn next_unreliable_fragment(&mut self) -> Option<Datagram> {
        let (seq, bytes) = self.unreliable.front()?;
        let key = MessageKey {
            reliable: false,
            epoch: self.epoch,
            seq: *seq,
        };
        let count = fragment::fragment_count(bytes.len()) as u8;
        let datagram = fragment::fragment(bytes, key, self.unreliable_fragment).ok();
        self.unreliable_fragment += 1;
        if self.unreliable_fragment >= count {
            self.unreliable.pop_front();
            self.unreliable_fragment = 0;
        }
        datagram
    }

    fn next_reliable_fragment(&mut self, now_us: u64) -> Option<Datagram> {
        let oldest = self.oldest_unacked();
        let config = self.config;
        // Lowest sequence number first: retransmissions of old messages go before new ones.
        let mut best: Option<(usize, u32)> = None;
        for (index, slot) in self.entries.iter_mut().enumerate() {
            let Some(entry) = slot else { continue };
            if entry.seq.wrapping_sub(oldest) >= config.window {
                continue;
            }
            if entry.pending == 0
                && entry
                    .last_sent_us
                    .is_some_and(|sent| now_us.saturating_sub(sent) >= entry.rto_us(&config))
            {
                entry.pending = entry.all_fragments();
                self.stats.retransmissions += 1;
            }
            if entry.pending != 0 && best.is_none_or(|(_, best_seq)| entry.seq < best_seq) {
                best = Some((index, entry.seq));
            }
        }
        let (index, _) = best?;
        let epoch = self.epoch;
        let entry = self.entries[index].as_mut()?;
        let fragment_index = entry.pending.trailing_zeros() as u8;
        entry.pending &= !(1 << fragment_index);
        if entry.pending == 0 {
            entry.last_sent_us = Some(now_us);
            entry.transmissions += 1;
        }
        let key = MessageKey {
            reliable: true,
            epoch,
            seq: entry.seq,
        };
        fragment::fragment(&entry.bytes[..entry.len], key, fragment_index).ok()
    }

    fn oldest_index(&self) -> Option<usize> {
        self.entries
            .iter()
            .enumerate()
            .filter_map(|(index, slot)| slot.as_ref().map(|entry| (index, entry.seq)))
            .min_by_key(|&(_, seq)| seq)
            .map(|(index, _)| index)
    }

    /// Release everything the acknowledgement covers.
    pub fn handle_ack(&mut self, ack: &Ack) {
        if ack.epoch != self.epoch {
            self.stats.stale_feedback += 1;
            return;
        }
        for slot in &mut self.entries {
            let acked = slot.as_ref().is_some_and(|entry| {
                entry.seq < ack.next_expected
                    || ack.received.iter().any(|range| range.contains(entry.seq))
            });
            if acked {
                *slot = None;
                self.stats.acked += 1;
            }
        }
    }

    /// Schedule the missing messages for retransmission (unless sent very recently).
    pub fn handle_nack(&mut self, nack: &Nack, now_us: u64) {
        if nack.epoch != self.epoch {
            self.stats.stale_feedback += 1;
            return;
        }
        for entry in self.entries.iter_mut().flatten() {
            if entry.pending != 0 || !nack.missing.iter().any(|range| range.contains(entry.seq)) {
                continue;
            }
            let recent = entry
                .last_sent_us
                .is_some_and(|sent| now_us.saturating_sub(sent) < self.config.nack_holdoff_us);
            if !recent {
                entry.pending = entry.all_fragments();
                self.stats.retransmissions += 1;
            }
        }
    }

    /// Take a feedback datagram from the ground: applies an `Ack` or `Nack` and returns the
    /// decoded packet (other packet types are returned untouched for the caller).
    pub fn handle_feedback(
        &mut self,
        datagram: &[u8],
        now_us: u64,
    ) -> Result<Packet, FeedbackError> {
        let (header, chunk) = DatagramHeader::parse(datagram)?;
        if header.count != 1 || header.key.reliable {
            return Err(FeedbackError::NotSingle);
        }
        let packet = envelope::decode(chunk)?;
        match &packet {
            Packet::Ack(ack) => self.handle_ack(ack),
            Packet::Nack(nack) => self.handle_nack(nack, now_us),
            _ => {}
        }
        Ok(packet)
    }
}
