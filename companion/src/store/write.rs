//! Writing to the store: batched packet commits (ack only after commit) and solutions.

use rusqlite::{OptionalExtension, Transaction, TransactionBehavior, params};

use super::records::*;
use super::{Store, StoreError, json_to_text, u64_to_sql};

/// What one [`Store::commit_batch`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct BatchOutcome {
    /// Per packet in input order: `true` where it was new, `false` where it was already stored.
    pub inserted: Vec<bool>,
    /// Sessions that gained keyframes (or their header) in this batch, ascending, without repeats.
    pub updated_sessions: Vec<SessionId>,
    /// Streams seen for the first time in this batch.
    pub new_streams: Vec<StreamKey>,
}

impl BatchOutcome {
    /// Number of new (non-duplicate) packets.
    pub fn n_inserted(&self) -> usize {
        self.inserted.iter().filter(|&&b| b).count()
    }
}

impl Store {
    /// Stores a batch of accepted packets in one transaction. Packets already stored (same stream,
    /// channel and sequence number) are left alone and reported as duplicates. When this returns `Ok`
    /// the batch is committed and the caller may acknowledge every packet of it; on `Err` nothing of the
    /// batch is stored.
    pub fn commit_batch(&mut self, packets: &[IncomingPacket]) -> Result<BatchOutcome, StoreError> {
        // IMMEDIATE: the ingest and the solve worker write through separate connections. A deferred
        // transaction that reads before it writes fails with SQLITE_BUSY at the read→write upgrade
        // without waiting on the busy timeout, so take the write lock (waiting for it) up front.
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)?;
        let mut outcome = BatchOutcome::default();
        let mut updated = std::collections::BTreeSet::new();
        for packet in packets {
            let (stream, created) = stream_in(&tx, packet.stream, packet.received_unix_ms)?;
            if created {
                outcome.new_streams.push(packet.stream);
            }
            let changed = tx
                .prepare_cached(
                    "INSERT OR IGNORE INTO packets (stream_id, reliable, seq, kind, received_unix_ms, payload)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
                )?
                .execute(params![
                    stream,
                    packet.reliable,
                    packet.seq,
                    packet.content.kind(),
                    packet.received_unix_ms,
                    packet.payload
                ])?;
            let is_new = changed == 1;
            outcome.inserted.push(is_new);
            if !is_new {
                continue;
            }
            match &packet.content {
                PacketContent::Header(header) => {
                    let key = SessionKey {
                        system_id: packet.stream.system_id,
                        component_id: packet.stream.component_id,
                        session_uid: header.session_uid,
                    };
                    let session = put_header(&tx, key, header, packet.received_unix_ms)?;
                    let attached = tx
                        .prepare_cached(
                            "UPDATE streams SET session_id = ?2 WHERE id = ?1 AND session_id IS NULL",
                        )?
                        .execute(params![stream, session])?;
                    if attached == 1 {
                        updated.insert(session);
                    }
                }
                PacketContent::Keyframe(keyframe) => {
                    if put_keyframe(&tx, stream, keyframe)?
                        && let Some(session) = stream_session(&tx, stream)?
                    {
                        updated.insert(session);
                    }
                }
                PacketContent::Status(status) => put_status(&tx, stream, packet.seq, status)?,
                PacketContent::Conductors
                | PacketContent::Ties
                | PacketContent::Other
                | PacketContent::Invalid => {}
            }
        }
        tx.commit()?;
        outcome.updated_sessions = updated.into_iter().collect();
        Ok(outcome)
    }

    /// Stores a solution with its span results; returns its id.
    pub fn insert_solution(
        &mut self,
        session_id: Option<SessionId>,
        created_unix_ms: i64,
        n_keyframes: u32,
        settings: &serde_json::Value,
        summary: &serde_json::Value,
        spans: &[SpanRecord],
    ) -> Result<i64, StoreError> {
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)?;
        tx.execute(
            "INSERT INTO solutions (session_id, created_unix_ms, n_keyframes, settings_json, summary_json)
             VALUES (?1, ?2, ?3, ?4, ?5)",
            params![
                session_id,
                created_unix_ms,
                n_keyframes,
                json_to_text(settings, "solution settings")?,
                json_to_text(summary, "solution summary")?
            ],
        )?;
        let id = tx.last_insert_rowid();
        {
            let mut stmt = tx.prepare_cached(
                "INSERT OR REPLACE INTO spans (solution_id, span, phase, from_tower, to_tower, true_sag_m,
                     sag_m, parabola_sag_m, catenary_sag_m, perp_sag_m, sigma_m, n_spacers, status, detail_json)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14)",
            )?;
            for s in spans {
                stmt.execute(params![
                    id,
                    s.span,
                    s.phase,
                    s.from_tower,
                    s.to_tower,
                    s.true_sag_m,
                    s.sag_m,
                    s.parabola_sag_m,
                    s.catenary_sag_m,
                    s.perp_sag_m,
                    s.sigma_m,
                    s.n_spacers,
                    s.status,
                    json_to_text(&s.detail, "span detail")?
                ])?;
            }
        }
        tx.commit()?;
        Ok(id)
    }
}

/// Finds or creates a stream inside a transaction; `true` when created.
fn stream_in(
    tx: &Transaction<'_>,
    key: StreamKey,
    now_unix_ms: i64,
) -> Result<(i64, bool), StoreError> {
    let found: Option<i64> = tx
        .prepare_cached(
            "SELECT id FROM streams WHERE system_id = ?1 AND component_id = ?2 AND epoch = ?3",
        )?
        .query_row(params![key.system_id, key.component_id, key.epoch], |r| {
            r.get(0)
        })
        .optional()?;
    if let Some(id) = found {
        return Ok((id, false));
    }
    tx.prepare_cached(
        "INSERT INTO streams (system_id, component_id, epoch, first_seen_unix_ms) VALUES (?1, ?2, ?3, ?4)",
    )?
    .execute(params![key.system_id, key.component_id, key.epoch, now_unix_ms])?;
    Ok((tx.last_insert_rowid(), true))
}

fn stream_session(tx: &Transaction<'_>, stream: i64) -> Result<Option<SessionId>, StoreError> {
    Ok(tx
        .prepare_cached("SELECT session_id FROM streams WHERE id = ?1")?
        .query_row(params![stream], |r| r.get::<_, Option<i64>>(0))?)
}

/// Creates the session of `key` or refreshes its header (a re-sent header replaces the stored one).
fn put_header(
    tx: &Transaction<'_>,
    key: SessionKey,
    h: &SessionHeader,
    now_unix_ms: i64,
) -> Result<SessionId, StoreError> {
    let header_json = json_to_text(h, "session header")?;
    tx.prepare_cached(
        "INSERT INTO sessions (system_id, component_id, session_uid, first_seen_unix_ms, origin_lat_deg,
             origin_lon_deg, origin_h_m, header_json)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)
         ON CONFLICT (system_id, component_id, session_uid) DO UPDATE SET
             origin_lat_deg = excluded.origin_lat_deg, origin_lon_deg = excluded.origin_lon_deg,
             origin_h_m = excluded.origin_h_m, header_json = excluded.header_json",
    )?
    .execute(params![
        key.system_id,
        key.component_id,
        key.session_uid,
        now_unix_ms,
        h.origin.lat_deg,
        h.origin.lon_deg,
        h.origin.h_m,
        header_json
    ])?;
    Ok(tx
        .prepare_cached(
            "SELECT id FROM sessions WHERE system_id = ?1 AND component_id = ?2 AND session_uid = ?3",
        )?
        .query_row(params![key.system_id, key.component_id, key.session_uid], |r| r.get(0))?)
}

/// Inserts a keyframe and its detections; `false` when that frame id was already stored for the stream
/// (a keyframe re-sent under a new sequence number is not stored twice).
fn put_keyframe(tx: &Transaction<'_>, stream: i64, k: &KeyframeRecord) -> Result<bool, StoreError> {
    // A pose-less keyframe stores zeros with pose_valid = 0 (columns stay NOT NULL and finite).
    let (valid, p, q, hs, vs, qs, fix) = match &k.pose {
        Some(pose) => (
            1,
            pose.position_enu_m,
            pose.world_from_camera.into_inner(),
            pose.horizontal_sigma_m,
            pose.vertical_sigma_m,
            pose.attitude_sigma_rad,
            pose.gnss_fix_type,
        ),
        None => (
            0,
            nalgebra::Vector3::zeros(),
            nalgebra::Quaternion::identity(),
            0.0,
            0.0,
            0.0,
            0,
        ),
    };
    let changed = tx
        .prepare_cached(
            "INSERT OR IGNORE INTO keyframes (stream_id, frame_id, capture_time_us, pose_valid, east_m, north_m,
                 up_m, wfc_w, wfc_x, wfc_y, wfc_z, horizontal_sigma_m, vertical_sigma_m, attitude_sigma_rad,
                 gnss_fix_type)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15)",
        )?
        .execute(params![
            stream,
            k.frame_id,
            u64_to_sql(k.capture_time_us, "capture_time_us")?,
            valid,
            p.x,
            p.y,
            p.z,
            q.w,
            q.i,
            q.j,
            q.k,
            hs,
            vs,
            qs,
            fix
        ])?;
    if changed == 0 {
        return Ok(false);
    }
    let keyframe_id = tx.last_insert_rowid();
    let mut stmt = tx.prepare_cached(
        "INSERT INTO detections (keyframe_id, det_index, u_px, v_px, area_px, score, flags)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
    )?;
    for (i, d) in k.detections.iter().enumerate() {
        stmt.execute(params![
            keyframe_id,
            i as i64,
            d.u_px,
            d.v_px,
            d.area_px,
            d.score,
            d.flags
        ])?;
    }
    Ok(true)
}

fn put_status(
    tx: &Transaction<'_>,
    stream: i64,
    seq: u32,
    s: &StatusRecord,
) -> Result<(), StoreError> {
    tx.prepare_cached(
        "INSERT OR IGNORE INTO status (stream_id, seq, time_us, status_json) VALUES (?1, ?2, ?3, ?4)",
    )?
    .execute(params![
        stream,
        seq,
        u64_to_sql(s.time_us, "status time_us")?,
        json_to_text(&s.status, "status")?
    ])?;
    Ok(())
}
