//! The SQLite schema of the ground store and its migrations.
//!
//! The schema version lives in `PRAGMA user_version`. Each entry of [`MIGRATIONS`] takes the database from
//! version `i` to `i + 1`; [`migrate`] applies the missing ones inside one transaction, so a crash during a
//! migration leaves the previous version intact.

use rusqlite::Connection;

use super::StoreError;

/// The schema version this build writes and reads.
pub const SCHEMA_VERSION: i64 = MIGRATIONS.len() as i64;

/// Migration `i` takes the schema from version `i` to version `i + 1`.
const MIGRATIONS: &[&str] = &[
    // v1: sessions, sender streams, raw packets, decoded keyframes/detections/status, solutions, spans.
    r#"
    CREATE TABLE sessions (
        id                  INTEGER PRIMARY KEY,
        system_id           INTEGER NOT NULL,
        component_id        INTEGER NOT NULL,
        session_uid         INTEGER NOT NULL,
        first_seen_unix_ms  INTEGER NOT NULL,
        origin_lat_deg      REAL NOT NULL,
        origin_lon_deg      REAL NOT NULL,
        origin_h_m          REAL NOT NULL,
        header_json         TEXT NOT NULL,
        UNIQUE (system_id, component_id, session_uid)
    );

    -- One sender run: MAVLink system/component id and the sender's epoch (new at each onboard start).
    -- Its session is known once the stream's session header has arrived.
    CREATE TABLE streams (
        id                  INTEGER PRIMARY KEY,
        system_id           INTEGER NOT NULL,
        component_id        INTEGER NOT NULL,
        epoch               INTEGER NOT NULL,
        session_id          INTEGER REFERENCES sessions(id),
        first_seen_unix_ms  INTEGER NOT NULL,
        UNIQUE (system_id, component_id, epoch)
    );

    -- Every accepted (reassembled, de-duplicated) packet exactly as received: what was acknowledged.
    CREATE TABLE packets (
        stream_id           INTEGER NOT NULL REFERENCES streams(id),
        reliable            INTEGER NOT NULL,
        seq                 INTEGER NOT NULL,
        kind                TEXT    NOT NULL,
        received_unix_ms    INTEGER NOT NULL,
        payload             BLOB    NOT NULL,
        PRIMARY KEY (stream_id, reliable, seq)
    ) WITHOUT ROWID;

    CREATE TABLE keyframes (
        id                  INTEGER PRIMARY KEY,
        stream_id           INTEGER NOT NULL REFERENCES streams(id),
        frame_id            INTEGER NOT NULL,
        capture_time_us     INTEGER NOT NULL,
        pose_valid          INTEGER NOT NULL,
        east_m              REAL NOT NULL,
        north_m             REAL NOT NULL,
        up_m                REAL NOT NULL,
        wfc_w               REAL NOT NULL,
        wfc_x               REAL NOT NULL,
        wfc_y               REAL NOT NULL,
        wfc_z               REAL NOT NULL,
        horizontal_sigma_m  REAL NOT NULL,
        vertical_sigma_m    REAL NOT NULL,
        attitude_sigma_rad  REAL NOT NULL,
        gnss_fix_type       INTEGER NOT NULL,
        UNIQUE (stream_id, frame_id)
    );

    CREATE TABLE detections (
        keyframe_id         INTEGER NOT NULL REFERENCES keyframes(id),
        det_index           INTEGER NOT NULL,
        u_px                REAL NOT NULL,
        v_px                REAL NOT NULL,
        area_px             REAL NOT NULL,
        score               REAL NOT NULL,
        flags               INTEGER NOT NULL,
        PRIMARY KEY (keyframe_id, det_index)
    ) WITHOUT ROWID;

    CREATE TABLE status (
        stream_id           INTEGER NOT NULL REFERENCES streams(id),
        seq                 INTEGER NOT NULL,
        time_us             INTEGER NOT NULL,
        status_json         TEXT NOT NULL,
        PRIMARY KEY (stream_id, seq)
    ) WITHOUT ROWID;

    CREATE TABLE solutions (
        id                  INTEGER PRIMARY KEY,
        session_id          INTEGER REFERENCES sessions(id),
        created_unix_ms     INTEGER NOT NULL,
        n_keyframes         INTEGER NOT NULL,
        settings_json       TEXT NOT NULL,
        summary_json        TEXT NOT NULL
    );

    CREATE TABLE spans (
        solution_id         INTEGER NOT NULL REFERENCES solutions(id),
        span                INTEGER NOT NULL,
        phase               TEXT NOT NULL,
        from_tower          TEXT NOT NULL,
        to_tower            TEXT NOT NULL,
        true_sag_m          REAL,
        sag_m               REAL,
        parabola_sag_m      REAL,
        catenary_sag_m      REAL,
        perp_sag_m          REAL,
        sigma_m             REAL,
        n_spacers           INTEGER NOT NULL,
        status              TEXT NOT NULL,
        detail_json         TEXT NOT NULL,
        PRIMARY KEY (solution_id, span, phase)
    ) WITHOUT ROWID;

    CREATE INDEX keyframes_by_time ON keyframes (stream_id, capture_time_us);
    "#,
];

/// Brings the database to [`SCHEMA_VERSION`]. Refuses a database written by a newer build.
pub fn migrate(conn: &mut Connection) -> Result<i64, StoreError> {
    let found: i64 = conn.query_row("PRAGMA user_version", [], |r| r.get(0))?;
    if found > SCHEMA_VERSION {
        return Err(StoreError::SchemaTooNew {
            found,
            supported: SCHEMA_VERSION,
        });
    }
    if found == SCHEMA_VERSION {
        return Ok(found);
    }
    let tx = conn.transaction()?;
    for (i, sql) in MIGRATIONS.iter().enumerate().skip(found as usize) {
        tx.execute_batch(sql)
            .map_err(|source| StoreError::Migration {
                to_version: i as i64 + 1,
                source,
            })?;
    }
    tx.pragma_update(None, "user_version", SCHEMA_VERSION)?;
    tx.commit()?;
    Ok(SCHEMA_VERSION)
}
