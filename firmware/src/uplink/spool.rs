//! The crash-safe spool: an append-only journal of reliable messages and their
//! acknowledgements, replayed on restart so that neither a link outage nor a restart of the
//! onboard program loses a keyframe.
//!
//! File `journal.bin` in the spool directory is a sequence of records
//! `len: u32 LE | crc32: u32 LE | kind: u8 | id: u64 LE | payload`, where `len` counts
//! `kind + id + payload` and the CRC (ISO-HDLC) covers the same bytes. Kind 1 = data (payload =
//! the encoded packet), kind 2 = acknowledged (no payload). A record is appended (and flushed
//! to the OS; `fsync` every `sync_every` records) *before* the message is handed to the radio,
//! so a crash at any instant leaves every unacknowledged message in the journal. A torn or
//! corrupt tail (power cut mid-write) is detected by length/CRC, counted and cut off.
//!
//! Bounded: when the journal grows past `compact_bytes` it is rewritten with only the pending
//! records (temp file, fsync, rename); if pending data alone exceeds `max_bytes` the oldest
//! pending messages are dropped and counted — the one place where data can be lost, only after
//! an outage long enough to fill the disk budget.
//!
//! `epoch` (a small text file) counts program starts; the reliability layer uses it as its epoch.

use crc::{CRC_32_ISO_HDLC, Crc};
use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};

const CRC: Crc<u32> = Crc::<u32>::new(&CRC_32_ISO_HDLC);
const KIND_DATA: u8 = 1;
const KIND_ACK: u8 = 2;
const RECORD_HEADER: usize = 8;
const BODY_HEADER: usize = 9;
/// Largest payload a record may carry (longer lengths mean corruption).
pub const MAX_RECORD_PAYLOAD: usize = 4096;

/// Limits of the spool.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SpoolConfig {
    /// Pending data kept at most, bytes of payload.
    pub max_bytes: u64,
    /// Rewrite the journal when it is larger than this, bytes.
    pub compact_bytes: u64,
    /// `fsync` after this many appended records (1 = every record).
    pub sync_every: u32,
}

impl Default for SpoolConfig {
    fn default() -> Self {
        Self {
            max_bytes: 64 << 20,
            compact_bytes: 8 << 20,
            sync_every: 8,
        }
    }
}

/// Counters of the spool.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SpoolStats {
    /// Records found on open (both kinds).
    pub replayed_records: u64,
    /// Pending messages found on open.
    pub replayed_pending: u64,
    /// Bytes of a torn or corrupt tail cut off on open.
    pub truncated_tail_bytes: u64,
    /// Messages appended.
    pub appended: u64,
    /// Messages acknowledged.
    pub acked: u64,
    /// Pending messages dropped because the spool was full.
    pub dropped_full: u64,
    /// Compactions done.
    pub compactions: u64,
    /// Write errors (disk full, read-only): the message stays in memory only.
    pub write_errors: u64,
}

/// Why the spool cannot be opened.
#[derive(Debug, thiserror::Error)]
pub enum SpoolError {
    /// Directory or file I/O failed.
    #[error("spool {path}: {source}")]
    Io {
        /// Path involved.
        path: String,
        /// OS error.
        source: io::Error,
    },
}

/// The spool.
#[derive(Debug)]
pub struct Spool {
    dir: PathBuf,
    config: SpoolConfig,
    file: File,
    file_len: u64,
    pending: BTreeMap<u64, Vec<u8>>,
    pending_bytes: u64,
    next_id: u64,
    epoch: u16,
    unsynced: u32,
    stats: SpoolStats,
}

fn io_err(path: &Path) -> impl FnOnce(io::Error) -> SpoolError + '_ {
    move |source| SpoolError::Io {
        path: path.display().to_string(),
        source,
    }
}

fn encode_record(kind: u8, id: u64, payload: &[u8]) -> Vec<u8> {
    let mut body = Vec::with_capacity(BODY_HEADER + payload.len());
    body.push(kind);
    body.extend_from_slice(&id.to_le_bytes());
    body.extend_from_slice(payload);
    let mut out = Vec::with_capacity(RECORD_HEADER + body.len());
    out.extend_from_slice(&(body.len() as u32).to_le_bytes());
    out.extend_from_slice(&CRC.checksum(&body).to_le_bytes());
    out.extend_from_slice(&body);
    out
}

/// One journal record: kind, packet id, payload.
type Record<'a> = (u8, u64, &'a [u8]);

/// Parse records from journal bytes; returns the records and the length of the valid prefix.
fn parse_records(bytes: &[u8]) -> (Vec<Record<'_>>, usize) {
    let mut out = Vec::new();
    let mut pos = 0usize;
    while bytes.len() - pos >= RECORD_HEADER {
        let len = u32::from_le_bytes([bytes[pos], bytes[pos + 1], bytes[pos + 2], bytes[pos + 3]])
            as usize;
        let crc = u32::from_le_bytes([
            bytes[pos + 4],
            bytes[pos + 5],
            bytes[pos + 6],
            bytes[pos + 7],
        ]);
        if !(BODY_HEADER..=BODY_HEADER + MAX_RECORD_PAYLOAD).contains(&len)
            || bytes.len() - pos - RECORD_HEADER < len
        {
            break;
        }
        let body = &bytes[pos + RECORD_HEADER..pos + RECORD_HEADER + len];
        if CRC.checksum(body) != crc || !matches!(body[0], KIND_DATA | KIND_ACK) {
            break;
        }
        let mut id = [0u8; 8];
        id.copy_from_slice(&body[1..9]);
        out.push((body[0], u64::from_le_bytes(id), &body[9..]));
        pos += RECORD_HEADER + len;
    }
    (out, pos)
}

impl Spool {
    /// Open (or create) the spool in `dir`, replay the journal and bump the epoch.
    pub fn open(dir: impl AsRef<Path>, config: SpoolConfig) -> Result<Self, SpoolError> {
        let dir = dir.as_ref().to_path_buf();
        std::fs::create_dir_all(&dir).map_err(io_err(&dir))?;
        let epoch_path = dir.join("epoch");
        let previous: u16 = std::fs::read_to_string(&epoch_path)
            .ok()
            .and_then(|t| t.trim().parse().ok())
            .unwrap_or(0);
        let epoch = previous.wrapping_add(1);
        write_atomically(&dir, "epoch", format!("{epoch}\n").as_bytes())
            .map_err(io_err(&epoch_path))?;

        let path = dir.join("journal.bin");
        let mut bytes = Vec::new();
        match File::open(&path) {
            Ok(mut f) => {
                f.read_to_end(&mut bytes).map_err(io_err(&path))?;
            }
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(e) => return Err(io_err(&path)(e)),
        }
        let (records, valid) = parse_records(&bytes);
        let mut stats = SpoolStats {
            replayed_records: records.len() as u64,
            truncated_tail_bytes: (bytes.len() - valid) as u64,
            ..Default::default()
        };
        let mut pending = BTreeMap::new();
        let mut next_id = 0u64;
        for (kind, id, payload) in records {
            next_id = next_id.max(id + 1);
            match kind {
                KIND_DATA => {
                    pending.insert(id, payload.to_vec());
                }
                _ => {
                    pending.remove(&id);
                }
            }
        }
        if stats.truncated_tail_bytes > 0 {
            tracing::warn!(
                bytes = stats.truncated_tail_bytes,
                "spool journal had a torn tail; cut off"
            );
        }
        stats.replayed_pending = pending.len() as u64;
        let pending_bytes = pending.values().map(|v: &Vec<u8>| v.len() as u64).sum();
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(io_err(&path))?;
        let mut spool = Self {
            dir,
            config,
            file,
            file_len: valid as u64,
            pending,
            pending_bytes,
            next_id,
            epoch,
            unsynced: 0,
            stats,
        };
        // Start from a clean journal: only the valid pending records.
        spool.compact().map_err(io_err(&path))?;
        Ok(spool)
    }

    /// This run's epoch (1 on a fresh spool, +1 per start, wrapping).
    pub fn epoch(&self) -> u16 {
        self.epoch
    }

    /// Counters.
    pub fn stats(&self) -> SpoolStats {
        self.stats
    }

    /// Pending (unacknowledged) messages.
    pub fn pending_len(&self) -> usize {
        self.pending.len()
    }

    /// Pending messages in id order (oldest first), for replay after a restart.
    pub fn pending(&self) -> impl Iterator<Item = (u64, &[u8])> {
        self.pending.iter().map(|(id, v)| (*id, v.as_slice()))
    }

    /// Store a new message; returns its id. The message is in the journal (flushed to the OS)
    /// when this returns, unless a write error is counted.
    pub fn append(&mut self, payload: &[u8]) -> u64 {
        let id = self.next_id;
        self.next_id += 1;
        let payload = &payload[..payload.len().min(MAX_RECORD_PAYLOAD)];
        while self.pending_bytes + payload.len() as u64 > self.config.max_bytes {
            let Some((&old, _)) = self.pending.iter().next() else {
                break;
            };
            self.forget(old);
            self.stats.dropped_full += 1;
            tracing::warn!(id = old, "spool full: oldest pending message dropped");
        }
        self.pending.insert(id, payload.to_vec());
        self.pending_bytes += payload.len() as u64;
        self.stats.appended += 1;
        self.write_record(KIND_DATA, id, payload);
        id
    }

    /// Mark a message acknowledged.
    pub fn ack(&mut self, id: u64) {
        if self.forget(id) {
            self.stats.acked += 1;
            self.write_record(KIND_ACK, id, &[]);
        }
        if self.file_len > self.config.compact_bytes
            && let Err(e) = self.compact()
        {
            self.stats.write_errors += 1;
            tracing::warn!(error = %e, "spool compaction failed");
        }
    }

    /// The bytes of a pending message.
    pub fn get(&self, id: u64) -> Option<&[u8]> {
        self.pending.get(&id).map(Vec::as_slice)
    }

    /// Whether a message is still pending.
    pub fn is_pending(&self, id: u64) -> bool {
        self.pending.contains_key(&id)
    }

    fn forget(&mut self, id: u64) -> bool {
        match self.pending.remove(&id) {
            Some(v) => {
                self.pending_bytes -= v.len() as u64;
                true
            }
            None => false,
        }
    }

    fn write_record(&mut self, kind: u8, id: u64, payload: &[u8]) {
        let rec = encode_record(kind, id, payload);
        let result = self.file.write_all(&rec).and_then(|()| {
            self.unsynced += 1;
            if self.unsynced >= self.config.sync_every.max(1) {
                self.unsynced = 0;
                self.file.sync_data()
            } else {
                Ok(())
            }
        });
        match result {
            Ok(()) => self.file_len += rec.len() as u64,
            Err(e) => {
                self.stats.write_errors += 1;
                tracing::warn!(error = %e, "spool write failed");
            }
        }
    }

    /// Flush everything to disk.
    pub fn sync(&mut self) -> io::Result<()> {
        self.unsynced = 0;
        self.file.sync_data()
    }

    /// Rewrite the journal with only the pending records.
    pub fn compact(&mut self) -> io::Result<()> {
        let mut bytes = Vec::new();
        for (id, payload) in &self.pending {
            bytes.extend_from_slice(&encode_record(KIND_DATA, *id, payload));
        }
        write_atomically(&self.dir, "journal.bin", &bytes)?;
        self.file = OpenOptions::new()
            .append(true)
            .open(self.dir.join("journal.bin"))?;
        self.file_len = bytes.len() as u64;
        self.stats.compactions += 1;
        Ok(())
    }
}

/// Write `name` in `dir` via a temporary file, fsync and rename (atomic on POSIX).
pub(crate) fn write_atomically(dir: &Path, name: &str, bytes: &[u8]) -> io::Result<()> {
    let tmp = dir.join(format!("{name}.tmp"));
    {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, dir.join(name))?;
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replay_after_restart_keeps_only_unacked() {
        let dir = tempfile::tempdir().unwrap();
        {
            let mut s = Spool::open(dir.path(), SpoolConfig::default()).unwrap();
            assert_eq!(s.epoch(), 1);
            let a = s.append(b"alpha");
            let b = s.append(b"beta");
            let _c = s.append(b"gamma");
            s.ack(b);
            s.ack(a);
            s.ack(a); // twice is harmless
            assert_eq!(s.stats().acked, 2);
        }
        let s = Spool::open(dir.path(), SpoolConfig::default()).unwrap();
        assert_eq!(s.epoch(), 2);
        let pending: Vec<(u64, Vec<u8>)> = s.pending().map(|(i, p)| (i, p.to_vec())).collect();
        assert_eq!(pending, vec![(2, b"gamma".to_vec())]);
        // New ids continue after the replayed ones.
        let mut s = s;
        assert_eq!(s.append(b"delta"), 3);
    }

    #[test]
    fn torn_tail_is_cut_off() {
        let dir = tempfile::tempdir().unwrap();
        {
            let mut s = Spool::open(dir.path(), SpoolConfig::default()).unwrap();
            s.append(b"one");
            s.append(b"two");
            s.sync().unwrap();
        }
        let path = dir.path().join("journal.bin");
        let mut bytes = std::fs::read(&path).unwrap();
        let full = bytes.len();
        bytes.truncate(full - 2); // a crash in the middle of the second record
        std::fs::write(&path, &bytes).unwrap();
        let s = Spool::open(dir.path(), SpoolConfig::default()).unwrap();
        assert_eq!(s.pending_len(), 1);
        assert!(s.stats().truncated_tail_bytes > 0);
        // Garbage after a valid record is also cut.
        let mut bytes = std::fs::read(&path).unwrap();
        bytes.extend_from_slice(&[0xff; 40]);
        std::fs::write(&path, &bytes).unwrap();
        let s = Spool::open(dir.path(), SpoolConfig::default()).unwrap();
        assert_eq!(s.pending_len(), 1);
        assert_eq!(s.stats().truncated_tail_bytes, 40);
    }

    #[test]
    fn bounded_and_compacted() {
        let dir = tempfile::tempdir().unwrap();
        let config = SpoolConfig {
            max_bytes: 100,
            compact_bytes: 300,
            sync_every: 1,
        };
        let mut s = Spool::open(dir.path(), config).unwrap();
        for _ in 0..20 {
            s.append(&[7u8; 30]);
        }
        assert_eq!(s.pending_len(), 3);
        assert_eq!(s.stats().dropped_full, 17);
        let ids: Vec<u64> = s.pending().map(|(i, _)| i).collect();
        for id in ids {
            s.ack(id);
        }
        assert!(s.stats().compactions >= 2);
        assert!(
            std::fs::metadata(dir.path().join("journal.bin"))
                .unwrap()
                .len()
                < 300
        );
    }
}
