//! Reading from the store: sessions, keyframes with detections, raw packets, solutions.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rusqlite::{OptionalExtension, Row, params};

use super::records::*;
use super::{Store, StoreError, checked_u8, checked_u16, checked_u32, checked_u64, text_to_json};

/// Row counts of one session.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SessionCounts {
    pub packets: u64,
    pub keyframes: u64,
    pub detections: u64,
    pub status: u64,
}

/// A raw accepted packet as stored.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoredPacket {
    pub stream: StreamKey,
    pub reliable: bool,
    pub seq: u32,
    pub received_unix_ms: i64,
    pub payload: Vec<u8>,
}

const SESSION_COLUMNS: &str = "SELECT id, system_id, component_id, session_uid, first_seen_unix_ms, header_json FROM sessions";

impl Store {
    /// All sessions, oldest first.
    pub fn sessions(&self) -> Result<Vec<SessionRecord>, StoreError> {
        let mut stmt = self
            .conn
            .prepare_cached(&format!("{SESSION_COLUMNS} ORDER BY id"))?;
        let rows = stmt.query_map([], raw_session)?;
        rows.map(|r| r.map_err(StoreError::from).and_then(finish_session))
            .collect()
    }

    /// One session by id.
    pub fn session(&self, id: SessionId) -> Result<SessionRecord, StoreError> {
        let raw = self
            .conn
            .prepare_cached(&format!("{SESSION_COLUMNS} WHERE id = ?1"))?
            .query_row(params![id], raw_session)
            .optional()?
            .ok_or(StoreError::UnknownSession(id))?;
        finish_session(raw)
    }

    /// Keyframes of a session (over all its streams, without repeats) with their detections, in
    /// capture-time order.
    pub fn keyframes(&self, session: SessionId) -> Result<Vec<KeyframeRecord>, StoreError> {
        let mut frames: Vec<KeyframeRecord> = Vec::new();
        let mut index = std::collections::HashMap::new();
        let mut stmt = self.conn.prepare_cached(
            "SELECT k.id, s.epoch, k.frame_id, k.capture_time_us, k.pose_valid, k.east_m, k.north_m, k.up_m,
                    k.wfc_w, k.wfc_x, k.wfc_y, k.wfc_z, k.horizontal_sigma_m, k.vertical_sigma_m,
                    k.attitude_sigma_rad, k.gnss_fix_type
             FROM keyframes k JOIN streams s ON k.stream_id = s.id
             WHERE s.session_id = ?1 ORDER BY k.capture_time_us, s.epoch, k.frame_id",
        )?;
        let mut rows = stmt.query(params![session])?;
        // A keyframe re-sent from the spool after an onboard restart arrives under a new epoch: the same
        // (frame_id, capture time) within a session is one keyframe (the first stream's copy is kept).
        let mut seen = std::collections::HashSet::new();
        while let Some(r) = rows.next()? {
            let id: i64 = r.get(0)?;
            let frame = keyframe_row(r)?;
            if seen.insert((frame.frame_id, frame.capture_time_us)) {
                index.insert(id, frames.len());
                frames.push(frame);
            }
        }
        let mut stmt = self.conn.prepare_cached(
            "SELECT d.keyframe_id, d.u_px, d.v_px, d.area_px, d.score, d.flags
             FROM detections d JOIN keyframes k ON d.keyframe_id = k.id JOIN streams s ON k.stream_id = s.id
             WHERE s.session_id = ?1 ORDER BY d.keyframe_id, d.det_index",
        )?;
        let mut rows = stmt.query(params![session])?;
        while let Some(r) = rows.next()? {
            let keyframe_id: i64 = r.get(0)?;
            let det = DetectionRecord {
                u_px: r.get(1)?,
                v_px: r.get(2)?,
                area_px: r.get(3)?,
                score: r.get(4)?,
                flags: checked_u8(r.get(5)?, "detection flags")?,
            };
            if let Some(&i) = index.get(&keyframe_id) {
                frames[i].detections.push(det);
            }
        }
        Ok(frames)
    }

    /// The stored packets of one content kind of a session, decoded and taken apart by `take` (which names the
    /// kind of a packet of another kind), with their stream's epoch, by stream and sequence.
    fn decoded_packets<T>(
        &self,
        session: SessionId,
        kind: &'static str,
        take: impl Fn(sagscope_protocol::packets::Packet) -> Result<T, &'static str>,
    ) -> Result<Vec<(u16, T)>, StoreError> {
        let mut stmt = self.conn.prepare_cached(
            "SELECT s.epoch, p.payload FROM packets p JOIN streams s ON p.stream_id = s.id
             WHERE s.session_id = ?1 AND p.kind = ?2 ORDER BY s.id, p.seq",
        )?;
        let mut rows = stmt.query(params![session, kind])?;
        let mut out = Vec::new();
        while let Some(r) = rows.next()? {
            let epoch = checked_u16(r.get(0)?, "epoch")?;
            let payload: Vec<u8> = r.get(1)?;
            let packet = sagscope_protocol::envelope::decode(&payload).map_err(|e| {
                StoreError::UndecodablePacket {
                    kind,
                    reason: e.to_string(),
                }
            })?;
            let content = take(packet).map_err(|other| StoreError::UndecodablePacket {
                kind,
                reason: format!("it is a {other} packet"),
            })?;
            out.push((epoch, content));
        }
        Ok(out)
    }

    /// The conductor centreline samples of a session's keyframes, decoded from their stored packets, by
    /// stream and sequence (a keyframe re-sent under a new epoch may bring its samples twice: join on
    /// `(epoch, frame_id)` with [`Store::keyframes`]).
    pub fn conductor_samples(
        &self,
        session: SessionId,
    ) -> Result<Vec<ConductorSamplesRecord>, StoreError> {
        let kind = PacketContent::Conductors.kind();
        let packets = self.decoded_packets(session, kind, |p| match p {
            sagscope_protocol::packets::Packet::Conductors(c) => Ok(c),
            other => Err(other.kind()),
        })?;
        Ok(packets
            .into_iter()
            .map(|(epoch, c)| ConductorSamplesRecord {
                epoch,
                frame_id: c.frame_seq,
                samples: c
                    .samples
                    .iter()
                    .map(|s| {
                        let p = s.position_px();
                        CurveSampleRecord {
                            u_px: p.x,
                            v_px: p.y,
                            column: s.is_column(),
                            weight: s.weight(),
                        }
                    })
                    .collect(),
            })
            .collect())
    }

    /// The tie points of a session's keyframes, decoded from their stored packets, by stream and sequence
    /// (joined to [`Store::keyframes`] on `(epoch, frame_id)`, as the conductor samples).
    pub fn tie_points(&self, session: SessionId) -> Result<Vec<TiePointsRecord>, StoreError> {
        let kind = PacketContent::Ties.kind();
        let packets = self.decoded_packets(session, kind, |p| match p {
            sagscope_protocol::packets::Packet::Ties(t) => Ok(t),
            other => Err(other.kind()),
        })?;
        Ok(packets
            .into_iter()
            .map(|(epoch, t)| TiePointsRecord {
                epoch,
                frame_id: t.frame_seq,
                points: t
                    .points
                    .iter()
                    .map(|p| {
                        let px = p.position_px();
                        TiePointRecord {
                            track: p.track,
                            u_px: px.x,
                            v_px: px.y,
                        }
                    })
                    .collect(),
            })
            .collect())
    }

    /// Every accepted packet, by stream (first seen first), reliable channel first, then sequence.
    pub fn packets(&self) -> Result<Vec<StoredPacket>, StoreError> {
        let mut stmt = self.conn.prepare_cached(
            "SELECT s.system_id, s.component_id, s.epoch, p.reliable, p.seq, p.received_unix_ms, p.payload
             FROM packets p JOIN streams s ON p.stream_id = s.id
             ORDER BY s.id, p.reliable DESC, p.seq",
        )?;
        let mut rows = stmt.query([])?;
        let mut out = Vec::new();
        while let Some(r) = rows.next()? {
            out.push(StoredPacket {
                stream: StreamKey {
                    system_id: checked_u8(r.get(0)?, "system_id")?,
                    component_id: checked_u8(r.get(1)?, "component_id")?,
                    epoch: checked_u16(r.get(2)?, "epoch")?,
                },
                reliable: r.get(3)?,
                seq: checked_u32(r.get(4)?, "packet seq")?,
                received_unix_ms: r.get(5)?,
                payload: r.get(6)?,
            });
        }
        Ok(out)
    }

    /// Reliable-channel sequence numbers already accepted on a stream, ascending (lets a restarted
    /// receiver acknowledge what it already has).
    pub fn accepted_seqs(&self, stream: StreamKey) -> Result<Vec<u32>, StoreError> {
        let mut stmt = self.conn.prepare_cached(
            "SELECT p.seq FROM packets p JOIN streams s ON p.stream_id = s.id
             WHERE s.system_id = ?1 AND s.component_id = ?2 AND s.epoch = ?3 AND p.reliable = 1
             ORDER BY p.seq",
        )?;
        let mut rows = stmt.query(params![stream.system_id, stream.component_id, stream.epoch])?;
        let mut out = Vec::new();
        while let Some(r) = rows.next()? {
            out.push(checked_u32(r.get(0)?, "packet seq")?);
        }
        Ok(out)
    }

    /// Row counts of a session.
    pub fn counts(&self, session: SessionId) -> Result<SessionCounts, StoreError> {
        let count = |sql: &str| -> Result<u64, StoreError> {
            let n: i64 = self
                .conn
                .prepare_cached(sql)?
                .query_row(params![session], |r| r.get(0))?;
            checked_u64(n, "row count")
        };
        Ok(SessionCounts {
            packets: count(
                "SELECT COUNT(*) FROM packets p JOIN streams s ON p.stream_id = s.id WHERE s.session_id = ?1",
            )?,
            keyframes: count(
                "SELECT COUNT(*) FROM (SELECT DISTINCT k.frame_id, k.capture_time_us FROM keyframes k
                 JOIN streams s ON k.stream_id = s.id WHERE s.session_id = ?1)",
            )?,
            detections: count(
                "SELECT COUNT(*) FROM detections d JOIN keyframes k ON d.keyframe_id = k.id
                 JOIN streams s ON k.stream_id = s.id WHERE s.session_id = ?1",
            )?,
            status: count(
                "SELECT COUNT(*) FROM status t JOIN streams s ON t.stream_id = s.id WHERE s.session_id = ?1",
            )?,
        })
    }

    /// Status reports of a session in time order.
    pub fn status_reports(&self, session: SessionId) -> Result<Vec<StatusRecord>, StoreError> {
        let mut stmt = self.conn.prepare_cached(
            "SELECT t.time_us, t.status_json FROM status t JOIN streams s ON t.stream_id = s.id
             WHERE s.session_id = ?1 ORDER BY t.time_us, s.id, t.seq",
        )?;
        let mut rows = stmt.query(params![session])?;
        let mut out = Vec::new();
        while let Some(r) = rows.next()? {
            let text: String = r.get(1)?;
            out.push(StatusRecord {
                time_us: checked_u64(r.get(0)?, "status time_us")?,
                status: text_to_json(&text, "status")?,
            });
        }
        Ok(out)
    }

    /// The newest solution (of `session`, or of any session when `None`), with its spans.
    pub fn latest_solution(
        &self,
        session: Option<SessionId>,
    ) -> Result<Option<SolutionRecord>, StoreError> {
        let sql = match session {
            Some(_) => {
                "SELECT id, session_id, created_unix_ms, n_keyframes, settings_json, summary_json
                 FROM solutions WHERE session_id = ?1 ORDER BY id DESC LIMIT 1"
            }
            None => {
                "SELECT id, session_id, created_unix_ms, n_keyframes, settings_json, summary_json
                 FROM solutions WHERE ?1 IS NULL ORDER BY id DESC LIMIT 1"
            }
        };
        let head = self
            .conn
            .prepare_cached(sql)?
            .query_row(params![session], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, Option<i64>>(1)?,
                    r.get::<_, i64>(2)?,
                    r.get::<_, i64>(3)?,
                    r.get::<_, String>(4)?,
                    r.get::<_, String>(5)?,
                ))
            })
            .optional()?;
        let Some((id, session_id, created_unix_ms, n_keyframes, settings, summary)) = head else {
            return Ok(None);
        };
        let mut stmt = self.conn.prepare_cached(
            "SELECT span, phase, from_tower, to_tower, true_sag_m, sag_m, parabola_sag_m, catenary_sag_m,
                    perp_sag_m, sigma_m, n_spacers, status, detail_json
             FROM spans WHERE solution_id = ?1 ORDER BY span, phase",
        )?;
        let mut rows = stmt.query(params![id])?;
        let mut spans = Vec::new();
        while let Some(r) = rows.next()? {
            let detail: String = r.get(12)?;
            spans.push(SpanRecord {
                span: checked_u32(r.get(0)?, "span")?,
                phase: r.get(1)?,
                from_tower: r.get(2)?,
                to_tower: r.get(3)?,
                true_sag_m: r.get(4)?,
                sag_m: r.get(5)?,
                parabola_sag_m: r.get(6)?,
                catenary_sag_m: r.get(7)?,
                perp_sag_m: r.get(8)?,
                sigma_m: r.get(9)?,
                n_spacers: checked_u32(r.get(10)?, "n_spacers")?,
                status: r.get(11)?,
                detail: text_to_json(&detail, "span detail")?,
            });
        }
        Ok(Some(SolutionRecord {
            id,
            session_id,
            created_unix_ms,
            n_keyframes: checked_u32(n_keyframes, "n_keyframes")?,
            settings: text_to_json(&settings, "solution settings")?,
            summary: text_to_json(&summary, "solution summary")?,
            spans,
        }))
    }
}

type RawSession = (i64, i64, i64, i64, i64, String);

fn raw_session(r: &Row<'_>) -> rusqlite::Result<RawSession> {
    Ok((
        r.get(0)?,
        r.get(1)?,
        r.get(2)?,
        r.get(3)?,
        r.get(4)?,
        r.get(5)?,
    ))
}

fn finish_session(raw: RawSession) -> Result<SessionRecord, StoreError> {
    let (id, sys, comp, uid, first_seen_unix_ms, header_json) = raw;
    Ok(SessionRecord {
        id,
        key: SessionKey {
            system_id: checked_u8(sys, "system_id")?,
            component_id: checked_u8(comp, "component_id")?,
            session_uid: checked_u32(uid, "session_uid")?,
        },
        first_seen_unix_ms,
        header: text_to_json(&header_json, "session header")?,
    })
}

/// Columns: id, epoch, frame_id, capture_time_us, pose_valid, e, n, u, w, x, y, z, hσ, vσ, attσ, fix.
fn keyframe_row(r: &Row<'_>) -> Result<KeyframeRecord, StoreError> {
    let valid: i64 = r.get(4)?;
    let pose = if valid != 0 {
        let q = Quaternion::new(r.get(8)?, r.get(9)?, r.get(10)?, r.get(11)?);
        Some(PoseRecord {
            position_enu_m: Vector3::new(r.get(5)?, r.get(6)?, r.get(7)?),
            world_from_camera: UnitQuaternion::new_unchecked(q),
            horizontal_sigma_m: r.get(12)?,
            vertical_sigma_m: r.get(13)?,
            attitude_sigma_rad: r.get(14)?,
            gnss_fix_type: checked_u8(r.get(15)?, "gnss_fix_type")?,
        })
    } else {
        None
    };
    Ok(KeyframeRecord {
        epoch: checked_u16(r.get(1)?, "epoch")?,
        frame_id: checked_u32(r.get(2)?, "frame_id")?,
        capture_time_us: checked_u64(r.get(3)?, "capture_time_us")?,
        pose,
        detections: Vec::new(),
    })
}
