//! The receiving half of the reliability layer (see [`crate::reliability`]).

use heapless::Vec;

use crate::envelope::{self, MAX_PACKET_LEN};
use crate::fragment::{self, Datagram, DatagramHeader, MessageKey, ReassembleError, Reassembler};
use crate::packets::{Ack, MAX_RANGES, Nack, Packet, SeqRange, Sync};

use super::RECEIVE_WINDOW;

/// Tuning of a [`Receiver`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReceiverConfig {
    /// Send an `Ack` at most this often (when something new or a duplicate arrived).
    pub ack_interval_us: u64,
    /// Send a `Nack` for gaps at most this often.
    pub nack_interval_us: u64,
    /// Forget incomplete fragmented messages after this long.
    pub reassembly_timeout_us: u64,
}

impl Default for ReceiverConfig {
    fn default() -> Self {
        Self {
            ack_interval_us: 200_000,
            nack_interval_us: 500_000,
            reassembly_timeout_us: 10_000_000,
        }
    }
}

/// A message delivered by [`Receiver::handle_datagram`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Delivery<'a> {
    /// Channel, epoch and sequence number.
    pub key: MessageKey,
    /// The encoded packet (decode with [`crate::envelope::decode`]).
    pub bytes: &'a [u8],
}

/// A datagram the receiver could not use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ReceiveError {
    /// Malformed datagram or inconsistent fragment.
    #[error("bad datagram: {0}")]
    Datagram(#[from] ReassembleError),
}

/// Counters of a [`Receiver`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReceiverStats {
    /// Reliable messages delivered (each exactly once).
    pub delivered: u64,
    /// Unreliable messages delivered.
    pub delivered_unreliable: u64,
    /// Reliable datagrams for messages already delivered.
    pub duplicates: u64,
    /// Reliable datagrams beyond the receive window (dropped; the sender will resend).
    pub out_of_window: u64,
    /// Datagrams of a retired epoch.
    pub stale_epoch: u64,
    /// Epoch changes seen (sender restarts).
    pub epoch_changes: u64,
    /// Sequence numbers given up because the sender's `Sync` said they are settled.
    pub skipped: u64,
    /// `Sync` packets applied.
    pub syncs: u64,
}

/// How many retired epochs are remembered (their late datagrams are ignored).
const RETIRED_EPOCHS: usize = 4;
const WINDOW_WORDS: usize = RECEIVE_WINDOW as usize / 64;

/// Selective-repeat receiver with `SLOTS` fragmented messages in reassembly at most.
pub struct Receiver<const SLOTS: usize = 8> {
    config: ReceiverConfig,
    epoch: Option<u16>,
    retired: [Option<u16>; RETIRED_EPOCHS],
    retired_next: usize,
    /// Every sequence number below `base` has been delivered or given up.
    base: u32,
    /// Bit `seq % RECEIVE_WINDOW` is set when `seq` in `base .. base + RECEIVE_WINDOW` arrived.
    window: [u64; WINDOW_WORDS],
    /// One past the highest sequence number received in this epoch.
    high: u32,
    reassembler: Reassembler<SLOTS>,
    ack_due: bool,
    last_ack_us: Option<u64>,
    last_nack_us: Option<u64>,
    feedback_seq: u32,
    out: [u8; MAX_PACKET_LEN],
    stats: ReceiverStats,
}

impl<const SLOTS: usize> Receiver<SLOTS> {
    /// A receiver with no state (it adopts the epoch of the first datagram it sees).
    pub fn new(config: ReceiverConfig) -> Self {
        Self {
            config,
            epoch: None,
            retired: [None; RETIRED_EPOCHS],
            retired_next: 0,
            base: 0,
            window: [0; WINDOW_WORDS],
            high: 0,
            reassembler: Reassembler::new(config.reassembly_timeout_us),
            ack_due: false,
            last_ack_us: None,
            last_nack_us: None,
            feedback_seq: 0,
            out: [0; MAX_PACKET_LEN],
            stats: ReceiverStats::default(),
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> ReceiverStats {
        self.stats
    }

    /// Epoch of the sender being followed.
    pub fn epoch(&self) -> Option<u16> {
        self.epoch
    }

    /// All reliable sequence numbers below this one are settled.
    pub fn next_expected(&self) -> u32 {
        self.base
    }

    fn bit(&self, seq: u32) -> bool {
        let slot = (seq % RECEIVE_WINDOW) as usize;
        self.window[slot / 64] & (1 << (slot % 64)) != 0
    }

    fn set_bit(&mut self, seq: u32, on: bool) {
        let slot = (seq % RECEIVE_WINDOW) as usize;
        if on {
            self.window[slot / 64] |= 1 << (slot % 64);
        } else {
            self.window[slot / 64] &= !(1 << (slot % 64));
        }
    }

    fn received(&self, seq: u32) -> bool {
        seq < self.base || (seq - self.base < RECEIVE_WINDOW && self.bit(seq))
    }

    fn adopt_epoch(&mut self, epoch: u16) -> bool {
        if self.epoch == Some(epoch) {
            return true;
        }
        if self.retired.contains(&Some(epoch)) {
            self.stats.stale_epoch += 1;
            return false;
        }
        if let Some(old) = self.epoch {
            self.retired[self.retired_next] = Some(old);
            self.retired_next = (self.retired_next + 1) % RETIRED_EPOCHS;
            self.stats.epoch_changes += 1;
        }
        self.epoch = Some(epoch);
        self.base = 0;
        self.high = 0;
        self.window = [0; WINDOW_WORDS];
        self.ack_due = false;
        true
    }

    /// Advance `base` to `new_base`, giving up on anything missing below it.
    fn advance_to(&mut self, new_base: u32) {
        while self.base < new_base {
            if new_base - self.base >= RECEIVE_WINDOW && self.window == [0; WINDOW_WORDS] {
                self.stats.skipped += u64::from(new_base - self.base);
                self.base = new_base;
                break;
            }
            if !self.bit(self.base) {
                self.stats.skipped += 1;
            }
            self.set_bit(self.base, false);
            self.base += 1;
        }
        self.high = self.high.max(self.base);
        self.slide();
    }

    fn slide(&mut self) {
        while self.bit(self.base) && self.base < u32::MAX {
            self.set_bit(self.base, false);
            self.base += 1;
        }
    }

    fn apply_sync(&mut self, sync: &Sync) {
        if !self.adopt_epoch(sync.epoch) {
            return;
        }
        self.stats.syncs += 1;
        if sync.oldest_unacked > self.base {
            self.advance_to(sync.oldest_unacked);
            self.ack_due = true;
        }
    }

    /// Feed one datagram (a TUNNEL payload). Returns the message it completes, if it is new:
    /// every reliable message is delivered exactly once; duplicates give `Ok(None)`. `Sync`
    /// packets are consumed here. Malformed input gives an error and changes nothing.
    pub fn handle_datagram<'a>(
        &'a mut self,
        datagram: &'a [u8],
        now_us: u64,
    ) -> Result<Option<Delivery<'a>>, ReceiveError> {
        let (header, _) = DatagramHeader::parse(datagram)?;
        let key = header.key;
        if key.reliable {
            if !self.adopt_epoch(key.epoch) {
                return Ok(None);
            }
            if self.received(key.seq) {
                self.stats.duplicates += 1;
                self.ack_due = true;
                return Ok(None);
            }
            if key.seq - self.base >= RECEIVE_WINDOW {
                self.stats.out_of_window += 1;
                return Ok(None);
            }
        } else if self.epoch.is_some_and(|epoch| epoch != key.epoch)
            && self.retired.contains(&Some(key.epoch))
        {
            self.stats.stale_epoch += 1;
            return Ok(None);
        }
        let complete = match self.reassembler.push(datagram, now_us)? {
            Some(complete) => complete,
            None => return Ok(None),
        };
        let len = complete.bytes.len();
        self.out[..len].copy_from_slice(complete.bytes);
        if key.reliable {
            self.set_bit(key.seq, true);
            self.high = self.high.max(key.seq.saturating_add(1));
            self.slide();
            self.ack_due = true;
            self.stats.delivered += 1;
        } else {
            if let Ok(Packet::Sync(sync)) = envelope::decode(&self.out[..len]) {
                self.apply_sync(&sync);
                return Ok(None);
            }
            self.stats.delivered_unreliable += 1;
        }
        Ok(Some(Delivery {
            key,
            bytes: &self.out[..len],
        }))
    }

    fn ranges(&self, want_received: bool) -> Vec<SeqRange, MAX_RANGES> {
        let mut out: Vec<SeqRange, MAX_RANGES> = Vec::new();
        let mut run_start: Option<u32> = None;
        for seq in self.base..self.high {
            let matches = self.bit(seq) == want_received;
            match (matches, run_start) {
                (true, None) => run_start = Some(seq),
                (false, Some(first)) => {
                    if out
                        .push(SeqRange {
                            first,
                            last: seq - 1,
                        })
                        .is_err()
                    {
                        return out;
                    }
                    run_start = None;
                }
                _ => {}
            }
        }
        if let Some(first) = run_start {
            let _ = out.push(SeqRange {
                first,
                last: self.high - 1,
            });
        }
        out
    }

    /// Next feedback datagram (`Ack`, then `Nack` for gaps) to send to the sender, if due.
    pub fn poll_feedback(&mut self, now_us: u64) -> Option<Datagram> {
        let epoch = self.epoch?;
        let ack_time = self
            .last_ack_us
            .is_none_or(|last| now_us.saturating_sub(last) >= self.config.ack_interval_us);
        if self.ack_due && ack_time {
            self.ack_due = false;
            self.last_ack_us = Some(now_us);
            let ack = Packet::Ack(Ack {
                epoch,
                next_expected: self.base,
                received: self.ranges(true),
            });
            return self.feedback_datagram(&ack);
        }
        let gaps = self.high > self.base;
        let nack_time = self
            .last_nack_us
            .is_none_or(|last| now_us.saturating_sub(last) >= self.config.nack_interval_us);
        if gaps && nack_time {
            self.last_nack_us = Some(now_us);
            let nack = Packet::Nack(Nack {
                epoch,
                missing: self.ranges(false),
            });
            return self.feedback_datagram(&nack);
        }
        None
    }

    fn feedback_datagram(&mut self, packet: &Packet) -> Option<Datagram> {
        let mut buf = [0u8; fragment::MAX_CHUNK_LEN];
        let bytes = envelope::encode(packet, &mut buf).ok()?;
        let key = MessageKey {
            reliable: false,
            epoch: self.epoch?,
            seq: self.feedback_seq,
        };
        self.feedback_seq = self.feedback_seq.wrapping_add(1);
        fragment::fragment(bytes, key, 0).ok()
    }
}
