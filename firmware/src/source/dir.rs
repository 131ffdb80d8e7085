//! A directory of images (PNG or JPEG) with a `frames.csv` index: header `file,capture_time_us`,
//! one frame per line in capture order, file names relative to the directory.

use super::{FrameSource, SourceError};
use crate::frame::{CapturedFrame, RgbFrame};
use std::path::{Path, PathBuf};

/// One line of `frames.csv`, or the error it gave.
#[derive(Debug)]
enum Entry {
    Frame { path: PathBuf, capture_time_us: u64 },
    Bad { line: usize, reason: String },
}

/// Frames from an image directory.
#[derive(Debug)]
pub struct DirSource {
    dir: PathBuf,
    entries: std::vec::IntoIter<Entry>,
    next_index: u64,
}

/// Why the directory cannot be used at all.
#[derive(Debug, thiserror::Error)]
pub enum DirSourceError {
    /// `frames.csv` missing or unreadable.
    #[error("cannot read {path}: {source}")]
    Index {
        /// The index file.
        path: String,
        /// OS error.
        source: std::io::Error,
    },
    /// The header is not `file,capture_time_us`.
    #[error("{path}: header must be `file,capture_time_us`, found {found:?}")]
    Header {
        /// The index file.
        path: String,
        /// What was there.
        found: String,
    },
}

impl DirSource {
    /// Open `dir/frames.csv`.
    pub fn open(dir: impl AsRef<Path>) -> Result<Self, DirSourceError> {
        let dir = dir.as_ref().to_path_buf();
        let index = dir.join("frames.csv");
        let text = std::fs::read_to_string(&index).map_err(|source| DirSourceError::Index {
            path: index.display().to_string(),
            source,
        })?;
        Self::from_index_text(dir, &text).map_err(|found| DirSourceError::Header {
            path: index.display().to_string(),
            found,
        })
    }

    /// Build from the text of an index (the header is checked; `Err` carries what was found).
    fn from_index_text(dir: PathBuf, text: &str) -> Result<Self, String> {
        let mut lines = text.lines().enumerate();
        let header = lines.next().map(|(_, l)| l.trim()).unwrap_or("");
        let cols: Vec<&str> = header.split(',').map(str::trim).collect();
        if cols.len() < 2 || cols[0] != "file" || cols[1] != "capture_time_us" {
            return Err(header.to_string());
        }
        let mut entries = Vec::new();
        for (i, raw) in lines {
            let line = i + 1;
            let raw = raw.trim();
            if raw.is_empty() || raw.starts_with('#') {
                continue;
            }
            let mut parts = raw.splitn(3, ',');
            let file = parts.next().unwrap_or("").trim().trim_matches('"');
            let time = parts.next().unwrap_or("").trim();
            let entry = if file.is_empty() || file.contains("..") || Path::new(file).is_absolute() {
                Entry::Bad {
                    line,
                    reason: format!("bad file name {file:?}"),
                }
            } else {
                match time.parse::<u64>() {
                    Ok(t) => Entry::Frame {
                        path: dir.join(file),
                        capture_time_us: t,
                    },
                    Err(_) => Entry::Bad {
                        line,
                        reason: format!("bad capture_time_us {time:?}"),
                    },
                }
            };
            entries.push(entry);
        }
        Ok(Self {
            dir,
            entries: entries.into_iter(),
            next_index: 0,
        })
    }
}

/// Decode an image file into rgb24.
pub fn load_rgb(path: &Path) -> Result<RgbFrame, SourceError> {
    let shown = || path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| SourceError::Read {
        path: shown(),
        source,
    })?;
    let img = image::load_from_memory(&bytes).map_err(|e| SourceError::Decode {
        path: shown(),
        reason: e.to_string(),
    })?;
    let rgb = img.into_rgb8();
    let (w, h) = rgb.dimensions();
    RgbFrame::new(w, h, rgb.into_raw()).map_err(|e| SourceError::Decode {
        path: shown(),
        reason: e.to_string(),
    })
}

impl FrameSource for DirSource {
    fn next_frame(&mut self) -> Option<Result<CapturedFrame, SourceError>> {
        let entry = self.entries.next()?;
        let index = self.next_index;
        self.next_index += 1;
        Some(match entry {
            Entry::Bad { line, reason } => Err(SourceError::BadIndexLine { line, reason }),
            Entry::Frame {
                path,
                capture_time_us,
            } => load_rgb(&path).map(|image| CapturedFrame {
                index,
                capture_time_us,
                image,
            }),
        })
    }

    fn describe(&self) -> String {
        format!("image directory {}", self.dir.display())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_parsing_keeps_going_past_bad_lines() {
        let text = "file,capture_time_us\na.png,100\nb.png,notanumber\n\n../x.png,5\nc.jpg,300\n";
        let mut s = DirSource::from_index_text(PathBuf::from("/nonexistent"), text).unwrap();
        // a.png does not exist: a read error, not a panic.
        assert!(matches!(
            s.next_frame(),
            Some(Err(SourceError::Read { .. }))
        ));
        assert!(matches!(
            s.next_frame(),
            Some(Err(SourceError::BadIndexLine { line: 3, .. }))
        ));
        assert!(matches!(
            s.next_frame(),
            Some(Err(SourceError::BadIndexLine { line: 5, .. }))
        ));
        assert!(matches!(
            s.next_frame(),
            Some(Err(SourceError::Read { .. }))
        ));
        assert!(s.next_frame().is_none());
        assert!(DirSource::from_index_text(PathBuf::new(), "name,time\n").is_err());
    }
}
