//! SQLite store of the ground station (rusqlite, bundled SQLite, WAL).
//!
//! Everything the ground accepts goes through here before it is acknowledged: [`Store::commit_batch`]
//! writes a batch of packets in one transaction and returns only after the commit, so the caller
//! acknowledges exactly what is on disk. With `synchronous = FULL` (the default) that survives a power loss;
//! `NORMAL` survives a killed process (`kill -9`) but not a power loss, and is faster.
//!
//! Layout: [`schema`] (tables, migrations), [`records`] (domain types), `write` (batched inserts,
//! solutions), `read` (queries for the solve loop and replay).

pub mod records;
pub mod schema;

mod read;
pub use read::{SessionCounts, StoredPacket};
mod write;

use std::path::Path;
use std::time::Duration;

use rusqlite::Connection;

pub use records::*;
pub use write::BatchOutcome;

/// Errors of the store.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("sqlite: {0}")]
    Sqlite(#[from] rusqlite::Error),
    #[error("database schema version {found} is newer than this build supports ({supported})")]
    SchemaTooNew { found: i64, supported: i64 },
    #[error("migration to schema version {to_version} failed: {source}")]
    Migration {
        to_version: i64,
        source: rusqlite::Error,
    },
    #[error("journal mode is {found:?}, expected \"wal\"")]
    NotWal { found: String },
    #[error("stored {what} is not valid JSON: {source}")]
    Json {
        what: &'static str,
        source: serde_json::Error,
    },
    #[error("stored value {what} = {value} is out of range")]
    OutOfRange { what: &'static str, value: i64 },
    #[error("unknown session id {0}")]
    UnknownSession(SessionId),
    #[error("a stored {kind} packet does not decode as one: {reason}")]
    UndecodablePacket { kind: &'static str, reason: String },
}

/// SQLite durability level of a commit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Durability {
    /// `synchronous = FULL`: the WAL is fsynced at every commit; survives power loss.
    #[default]
    Full,
    /// `synchronous = NORMAL`: survives a killed process, may lose the last commits on power loss.
    Normal,
}

/// The ground store: one SQLite connection in WAL mode.
pub struct Store {
    conn: Connection,
}

impl std::fmt::Debug for Store {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Store")
            .field("path", &self.conn.path())
            .finish()
    }
}

impl Store {
    /// Opens (creating if needed) the database at `path`, switches it to WAL and migrates the schema.
    pub fn open(path: impl AsRef<Path>, durability: Durability) -> Result<Self, StoreError> {
        let conn = Connection::open(path)?;
        Self::setup(conn, durability, true)
    }

    /// An in-memory store (tests, replay of a capture file without `--db`). Not WAL: memory databases
    /// have no journal file.
    pub fn open_in_memory() -> Result<Self, StoreError> {
        let conn = Connection::open_in_memory()?;
        Self::setup(conn, Durability::Normal, false)
    }

    fn setup(mut conn: Connection, durability: Durability, wal: bool) -> Result<Self, StoreError> {
        conn.busy_timeout(Duration::from_secs(5))?;
        if wal {
            let mode: String = conn.query_row("PRAGMA journal_mode = WAL", [], |r| r.get(0))?;
            if !mode.eq_ignore_ascii_case("wal") {
                return Err(StoreError::NotWal { found: mode });
            }
        }
        let sync = match durability {
            Durability::Full => "FULL",
            Durability::Normal => "NORMAL",
        };
        conn.pragma_update(None, "synchronous", sync)?;
        conn.pragma_update(None, "foreign_keys", "ON")?;
        schema::migrate(&mut conn)?;
        Ok(Store { conn })
    }

    /// The schema version of the open database.
    pub fn schema_version(&self) -> Result<i64, StoreError> {
        Ok(self
            .conn
            .query_row("PRAGMA user_version", [], |r| r.get(0))?)
    }

    /// The current SQLite journal mode (`"wal"` for a file store).
    pub fn journal_mode(&self) -> Result<String, StoreError> {
        Ok(self
            .conn
            .query_row("PRAGMA journal_mode", [], |r| r.get(0))?)
    }
}

fn json_to_text(value: &impl serde::Serialize, what: &'static str) -> Result<String, StoreError> {
    serde_json::to_string(value).map_err(|source| StoreError::Json { what, source })
}

fn text_to_json<T: serde::de::DeserializeOwned>(
    text: &str,
    what: &'static str,
) -> Result<T, StoreError> {
    serde_json::from_str(text).map_err(|source| StoreError::Json { what, source })
}

fn checked_u32(value: i64, what: &'static str) -> Result<u32, StoreError> {
    u32::try_from(value).map_err(|_| StoreError::OutOfRange { what, value })
}

fn checked_u8(value: i64, what: &'static str) -> Result<u8, StoreError> {
    u8::try_from(value).map_err(|_| StoreError::OutOfRange { what, value })
}

fn checked_u16(value: i64, what: &'static str) -> Result<u16, StoreError> {
    u16::try_from(value).map_err(|_| StoreError::OutOfRange { what, value })
}

fn checked_u64(value: i64, what: &'static str) -> Result<u64, StoreError> {
    u64::try_from(value).map_err(|_| StoreError::OutOfRange { what, value })
}

fn u64_to_sql(value: u64, what: &'static str) -> Result<i64, StoreError> {
    i64::try_from(value).map_err(|_| StoreError::OutOfRange {
        what,
        value: i64::MAX,
    })
}
