//! The survey session as the onboard keeps it across restarts: session id, ENU origin and the
//! next frame sequence number, in `session.txt` of the spool directory (written atomically).
//! A restart mid-survey therefore continues the same session with the same origin and
//! non-overlapping `frame_seq` values, so the ground's de-duplication by (session, frame_seq)
//! never mistakes a new keyframe for a replayed one.

use crate::uplink::spool::write_atomically;
use sagscope_protocol::geodesy::Geodetic;
use std::path::{Path, PathBuf};

/// Persistent session state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SessionState {
    /// Survey session id.
    pub session_id: u32,
    /// ENU origin, once chosen.
    pub origin: Option<Geodetic>,
    /// First frame_seq this run may use.
    pub next_frame_seq: u32,
}

/// The session file.
#[derive(Debug)]
pub struct SessionFile {
    dir: PathBuf,
}

impl SessionFile {
    /// The file in `dir` (the spool directory).
    pub fn new(dir: &Path) -> Self {
        Self {
            dir: dir.to_path_buf(),
        }
    }

    /// Read it (`None` when absent or unreadable).
    pub fn load(&self) -> Option<SessionState> {
        let text = std::fs::read_to_string(self.dir.join("session.txt")).ok()?;
        let f: Vec<&str> = text.split_whitespace().collect();
        if f.len() != 5 {
            return None;
        }
        let session_id = f[0].parse().ok()?;
        let next_frame_seq = f[4].parse().ok()?;
        let origin = match (
            f[1].parse::<f64>(),
            f[2].parse::<f64>(),
            f[3].parse::<f64>(),
        ) {
            (Ok(lat), Ok(lon), Ok(h)) => Geodetic::new(lat, lon, h),
            _ => None,
        };
        Some(SessionState {
            session_id,
            origin,
            next_frame_seq,
        })
    }

    /// Write it atomically.
    pub fn store(&self, s: &SessionState) -> std::io::Result<()> {
        let (lat, lon, h) = match s.origin {
            Some(o) => (
                format!("{:.10}", o.lat_deg),
                format!("{:.10}", o.lon_deg),
                format!("{:.4}", o.h_m),
            ),
            None => ("-".into(), "-".into(), "-".into()),
        };
        let text = format!("{} {lat} {lon} {h} {}\n", s.session_id, s.next_frame_seq);
        write_atomically(&self.dir, "session.txt", text.as_bytes())
    }
}

/// A fresh session id from the clock and process id.
pub fn new_session_id() -> u32 {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_micros())
        .unwrap_or(0);
    let mixed = (now as u64) ^ (u64::from(std::process::id()) << 40);
    (mixed ^ (mixed >> 32)) as u32 | 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_with_and_without_origin() {
        let dir = tempfile::tempdir().unwrap();
        let f = SessionFile::new(dir.path());
        assert!(f.load().is_none());
        let mut s = SessionState {
            session_id: 42,
            origin: None,
            next_frame_seq: 7,
        };
        f.store(&s).unwrap();
        assert_eq!(f.load(), Some(s));
        s.origin = Geodetic::new(30.5, 114.25, 21.5);
        f.store(&s).unwrap();
        let back = f.load().unwrap();
        assert_eq!(back.session_id, 42);
        assert!((back.origin.unwrap().lat_deg - 30.5).abs() < 1e-9);
    }
}
