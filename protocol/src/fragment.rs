//! Datagrams: one TUNNEL payload (≤ 128 bytes) = an 8-byte header + a chunk of an encoded packet.
//! Packets longer than [`MAX_CHUNK_LEN`] are split into up to [`MAX_FRAGMENTS`] datagrams and
//! put back together by a bounded [`Reassembler`] that tolerates loss, duplicates and reordering
//! and forgets incomplete packets after a timeout.
//!
//! Header layout (little-endian):
//!
//! | bytes | field | meaning |
//! | --- | --- | --- |
//! | 0 | `flags` | bit 0: reliable channel (`seq` is acknowledged); bits 1–7 reserved, zero |
//! | 1–2 | `epoch` | sender epoch (changes when the sender restarts) |
//! | 3–6 | `seq` | message sequence number (reliable and unreliable channels count separately) |
//! | 7 | `fragment` | high nibble: fragment index; low nibble: fragment count − 1 |
//!
//! Every fragment but the last carries exactly [`MAX_CHUNK_LEN`] bytes; the last carries 1 ..=
//! [`MAX_CHUNK_LEN`].

use heapless::Vec;

use crate::envelope::MAX_PACKET_LEN;

/// Size of a MAVLink TUNNEL payload, bytes.
pub const TUNNEL_PAYLOAD_LEN: usize = 128;
/// Size of the datagram header, bytes.
pub const HEADER_LEN: usize = 8;
/// Largest chunk of packet bytes in one datagram.
pub const MAX_CHUNK_LEN: usize = TUNNEL_PAYLOAD_LEN - HEADER_LEN;
/// Most fragments one packet may be split into.
pub const MAX_FRAGMENTS: usize = 8;
/// Header flag: the datagram belongs to the reliable channel.
pub const FLAG_RELIABLE: u8 = 1 << 0;

/// One TUNNEL payload.
pub type Datagram = Vec<u8, TUNNEL_PAYLOAD_LEN>;

/// Identifies one message: channel, sender epoch and sequence number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MessageKey {
    /// Reliable (acknowledged) channel or not.
    pub reliable: bool,
    /// Sender epoch.
    pub epoch: u16,
    /// Sequence number within the channel and epoch.
    pub seq: u32,
}

/// Parsed datagram header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DatagramHeader {
    /// Which message this fragment belongs to.
    pub key: MessageKey,
    /// Fragment index, `0 .. count`.
    pub index: u8,
    /// Number of fragments of the message, `1 ..= MAX_FRAGMENTS`.
    pub count: u8,
}

/// A datagram that cannot be split or put back together.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ReassembleError {
    /// Shorter than the header plus one byte.
    #[error("datagram of {len} bytes is shorter than the header plus one byte")]
    TooShort {
        /// Length received.
        len: usize,
    },
    /// Longer than a TUNNEL payload.
    #[error("datagram of {len} bytes is longer than {max}", max = TUNNEL_PAYLOAD_LEN)]
    TooLong {
        /// Length received.
        len: usize,
    },
    /// Reserved flag bits set.
    #[error("reserved header flag bits {bits:#04x} set")]
    UnknownFlags {
        /// The offending bits.
        bits: u8,
    },
    /// Fragment count above [`MAX_FRAGMENTS`].
    #[error("fragment count {count} exceeds {max}", max = MAX_FRAGMENTS)]
    TooManyFragments {
        /// Count found.
        count: u8,
    },
    /// Fragment index not below the count.
    #[error("fragment index {index} is not below the count {count}")]
    BadIndex {
        /// Index found.
        index: u8,
        /// Count found.
        count: u8,
    },
    /// A non-final fragment that is not exactly [`MAX_CHUNK_LEN`] long.
    #[error("fragment {index} carries {len} bytes; non-final fragments carry {max}", max = MAX_CHUNK_LEN)]
    BadChunkLength {
        /// Index of the fragment.
        index: u8,
        /// Its chunk length.
        len: usize,
    },
    /// A fragment whose count disagrees with earlier fragments of the same message.
    #[error("fragment count {found} disagrees with {expected} seen before for this message")]
    InconsistentCount {
        /// Count seen first.
        expected: u8,
        /// Count in this fragment.
        found: u8,
    },
}

/// A message that cannot be split.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FragmentError {
    /// Empty message.
    #[error("cannot fragment an empty message")]
    Empty,
    /// Longer than [`MAX_PACKET_LEN`].
    #[error("message of {len} bytes exceeds {max}", max = MAX_PACKET_LEN)]
    TooLong {
        /// Length given.
        len: usize,
    },
    /// Fragment index out of range for this message.
    #[error("fragment index {index} out of range for {count} fragments")]
    BadIndex {
        /// Requested index.
        index: u8,
        /// Fragments of the message.
        count: u8,
    },
}

impl DatagramHeader {
    /// Parse and check the header; returns it with the chunk that follows.
    pub fn parse(datagram: &[u8]) -> Result<(Self, &[u8]), ReassembleError> {
        if datagram.len() <= HEADER_LEN {
            return Err(ReassembleError::TooShort {
                len: datagram.len(),
            });
        }
        if datagram.len() > TUNNEL_PAYLOAD_LEN {
            return Err(ReassembleError::TooLong {
                len: datagram.len(),
            });
        }
        let (head, chunk) = datagram.split_at(HEADER_LEN);
        let flags = head[0];
        if flags & !FLAG_RELIABLE != 0 {
            return Err(ReassembleError::UnknownFlags {
                bits: flags & !FLAG_RELIABLE,
            });
        }
        let epoch = u16::from_le_bytes([head[1], head[2]]);
        let seq = u32::from_le_bytes([head[3], head[4], head[5], head[6]]);
        let index = head[7] >> 4;
        let count = (head[7] & 0x0f) + 1;
        if usize::from(count) > MAX_FRAGMENTS {
            return Err(ReassembleError::TooManyFragments { count });
        }
        if index >= count {
            return Err(ReassembleError::BadIndex { index, count });
        }
        if index + 1 < count && chunk.len() != MAX_CHUNK_LEN {
            return Err(ReassembleError::BadChunkLength {
                index,
                len: chunk.len(),
            });
        }
        let key = MessageKey {
            reliable: flags & FLAG_RELIABLE != 0,
            epoch,
            seq,
        };
        Ok((Self { key, index, count }, chunk))
    }

    /// The 8 header bytes.
    pub fn to_bytes(&self) -> [u8; HEADER_LEN] {
        let mut out = [0u8; HEADER_LEN];
        out[0] = if self.key.reliable { FLAG_RELIABLE } else { 0 };
        out[1..3].copy_from_slice(&self.key.epoch.to_le_bytes());
        out[3..7].copy_from_slice(&self.key.seq.to_le_bytes());
        out[7] = (self.index << 4) | (self.count.wrapping_sub(1) & 0x0f);
        out
    }
}

/// Number of datagrams a message of `len` bytes needs (0 for an empty message).
pub const fn fragment_count(len: usize) -> usize {
    len.div_ceil(MAX_CHUNK_LEN)
}

/// Datagram `index` of `message` under `key`.
pub fn fragment(message: &[u8], key: MessageKey, index: u8) -> Result<Datagram, FragmentError> {
    if message.is_empty() {
        return Err(FragmentError::Empty);
    }
    if message.len() > MAX_PACKET_LEN {
        return Err(FragmentError::TooLong { len: message.len() });
    }
    let count = fragment_count(message.len()) as u8;
    if index >= count {
        return Err(FragmentError::BadIndex { index, count });
    }
    let start = usize::from(index) * MAX_CHUNK_LEN;
    let end = (start + MAX_CHUNK_LEN).min(message.len());
    let header = DatagramHeader { key, index, count };
    let mut datagram = Datagram::new();
    // Capacity: HEADER_LEN + MAX_CHUNK_LEN == TUNNEL_PAYLOAD_LEN, so neither push can fail.
    let _ = datagram.extend_from_slice(&header.to_bytes());
    let _ = datagram.extend_from_slice(&message[start..end]);
    Ok(datagram)
}

/// All datagrams of `message` under `key`, in order.
pub fn split(
    message: &[u8],
    key: MessageKey,
) -> Result<Vec<Datagram, MAX_FRAGMENTS>, FragmentError> {
    let mut out = Vec::new();
    let count = fragment_count(message.len()).max(1) as u8;
    for index in 0..count {
        // `fragment` checks the length; at most MAX_FRAGMENTS datagrams are pushed.
        let _ = out.push(fragment(message, key, index)?);
    }
    Ok(out)
}

/// Counters of a [`Reassembler`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReassemblyStats {
    /// Messages completed.
    pub completed: u64,
    /// Fragments that were already held or belonged to a message completed recently.
    pub duplicates: u64,
    /// Incomplete messages dropped after the timeout.
    pub expired: u64,
    /// Incomplete messages dropped to make room for a new one.
    pub evicted: u64,
}

struct Slot {
    key: MessageKey,
    count: u8,
    received_mask: u8,
    last_len: usize,
    first_seen_us: u64,
    done: bool,
    buf: [u8; MAX_PACKET_LEN],
}

/// A complete message out of the [`Reassembler`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Complete<'a> {
    /// Which message.
    pub key: MessageKey,
    /// Its bytes (an encoded packet).
    pub bytes: &'a [u8],
}

/// How many recently completed messages are remembered to recognise late duplicates.
const RECENT_LEN: usize = 16;

/// Bounded reassembly of fragmented messages: `SLOTS` messages in progress at most, each
/// forgotten `timeout_us` after its first fragment arrived.
pub struct Reassembler<const SLOTS: usize> {
    slots: [Option<Slot>; SLOTS],
    recent: [Option<MessageKey>; RECENT_LEN],
    recent_next: usize,
    timeout_us: u64,
    stats: ReassemblyStats,
}

impl<const SLOTS: usize> Reassembler<SLOTS> {
    /// A reassembler that drops incomplete messages `timeout_us` after their first fragment.
    pub fn new(timeout_us: u64) -> Self {
        const { assert!(SLOTS > 0, "a reassembler needs at least one slot") };
        Self {
            slots: [const { None }; SLOTS],
            recent: [None; RECENT_LEN],
            recent_next: 0,
            timeout_us,
            stats: ReassemblyStats::default(),
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> ReassemblyStats {
        self.stats
    }

    /// Messages currently in progress.
    pub fn in_progress(&self) -> usize {
        self.slots
            .iter()
            .filter(|slot| slot.as_ref().is_some_and(|slot| !slot.done))
            .count()
    }

    /// Drop incomplete messages older than the timeout.
    pub fn expire(&mut self, now_us: u64) {
        for slot in &mut self.slots {
            if let Some(held) = slot {
                if held.done {
                    *slot = None;
                } else if now_us.saturating_sub(held.first_seen_us) > self.timeout_us {
                    *slot = None;
                    self.stats.expired += 1;
                }
            }
        }
    }

    /// Feed one datagram. Returns the message it completes, if any. A duplicate fragment gives
    /// `Ok(None)`; a malformed datagram gives an error and leaves the state unchanged.
    pub fn push<'a>(
        &'a mut self,
        datagram: &'a [u8],
        now_us: u64,
    ) -> Result<Option<Complete<'a>>, ReassembleError> {
        let (header, chunk) = DatagramHeader::parse(datagram)?;
        self.expire(now_us);
        if self.recent.contains(&Some(header.key)) {
            self.stats.duplicates += 1;
            return Ok(None);
        }
        if header.count == 1 {
            self.remember(header.key);
            self.stats.completed += 1;
            return Ok(Some(Complete {
                key: header.key,
                bytes: chunk,
            }));
        }
        let index = match self.find(header.key) {
            Some(index) => index,
            None => self.allocate(header, now_us),
        };
        let slot = match &mut self.slots[index] {
            Some(slot) => slot,
            None => return Ok(None), // unreachable: find/allocate return an occupied slot
        };
        if slot.count != header.count {
            return Err(ReassembleError::InconsistentCount {
                expected: slot.count,
                found: header.count,
            });
        }
        let bit = 1u8 << header.index;
        if slot.received_mask & bit != 0 {
            self.stats.duplicates += 1;
            return Ok(None);
        }
        let start = usize::from(header.index) * MAX_CHUNK_LEN;
        slot.buf[start..start + chunk.len()].copy_from_slice(chunk);
        slot.received_mask |= bit;
        if header.index + 1 == header.count {
            slot.last_len = chunk.len();
        }
        let all = if slot.count as usize == 8 {
            u8::MAX
        } else {
            (1u8 << slot.count) - 1
        };
        if slot.received_mask != all {
            return Ok(None);
        }
        let len = usize::from(slot.count - 1) * MAX_CHUNK_LEN + slot.last_len;
        // The slot stays readable for the returned borrow and is reused by a later push.
        slot.done = true;
        self.stats.completed += 1;
        let key = header.key;
        self.remember(key);
        match &self.slots[index] {
            Some(slot) => Ok(Some(Complete {
                key,
                bytes: &slot.buf[..len],
            })),
            None => Ok(None),
        }
    }

    fn find(&self, key: MessageKey) -> Option<usize> {
        self.slots.iter().position(|slot| {
            slot.as_ref()
                .is_some_and(|slot| !slot.done && slot.key == key)
        })
    }

    fn allocate(&mut self, header: DatagramHeader, now_us: u64) -> usize {
        let free = self
            .slots
            .iter()
            .position(|slot| slot.as_ref().is_none_or(|slot| slot.done));
        let index = match free {
            Some(free) => free,
            None => {
                self.stats.evicted += 1;
                self.slots
                    .iter()
                    .enumerate()
                    .min_by_key(|(_, slot)| slot.as_ref().map_or(0, |slot| slot.first_seen_us))
                    .map_or(0, |(index, _)| index)
            }
        };
        self.slots[index] = Some(Slot {
            key: header.key,
            count: header.count,
            received_mask: 0,
            last_len: 0,
            first_seen_us: now_us,
            done: false,
            buf: [0; MAX_PACKET_LEN],
        });
        index
    }

    fn remember(&mut self, key: MessageKey) {
        self.recent[self.recent_next] = Some(key);
        self.recent_next = (self.recent_next + 1) % RECENT_LEN;
    }
}
