//! Tower ledger (contract 1): CSV `tower_id,lat_deg,lon_deg,ground_h_m,attach_heights_m` or GeoJSON Point
//! features with the same properties; conversion into the session's ENU frame and span assignment.
//!
//! Spans are consecutive towers in ledger order: span `k` (from 1) joins tower `k − 1` and tower `k` (0-based).
//! Phases are listed left to right as seen from a tower looking towards the next; "right" is the horizontal
//! direction `along × up`.

use nalgebra::{Vector2, Vector3};
use sagscope_protocol::geodesy::{Geodetic, LocalFrame};

/// One tower as read from the ledger (geodetic).
#[derive(Debug, Clone, PartialEq)]
pub struct Tower {
    /// Tower identifier.
    pub id: String,
    /// Ground position at the tower (ellipsoidal height of the ground).
    pub ground: Geodetic,
    /// Attachment heights above the ground, `(phase, height_m)`, left to right towards the next tower.
    pub attach_heights_m: Vec<(String, f64)>,
}

/// The ledger as read, in line order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TowerLedger {
    /// Towers in line order.
    pub towers: Vec<Tower>,
}

/// A tower in the session's ENU frame.
#[derive(Debug, Clone, PartialEq)]
pub struct TowerEnu {
    /// Tower identifier.
    pub id: String,
    /// Ground point at the tower, ENU metres.
    pub ground_m: Vector3<f64>,
    /// Attachment heights above the ground, `(phase, height_m)`, left to right towards the next tower.
    pub attach_heights_m: Vec<(String, f64)>,
}

/// The ledger in ENU.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LedgerEnu {
    /// Towers in line order.
    pub towers: Vec<TowerEnu>,
}

/// Where a point lies relative to a span.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpanCoord {
    /// Span index from 1.
    pub span: usize,
    /// Horizontal distance along the span from its first tower, metres.
    pub along_m: f64,
    /// Signed horizontal offset from the tower line, positive to the right, metres.
    pub across_m: f64,
    /// Horizontal length of the span, metres.
    pub length_m: f64,
}

/// The physical corridor of a span's conductors, for gating candidate spacer positions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorridorGate {
    /// Allowed distance beyond a span's towers, metres.
    pub margin_m: f64,
    /// Largest horizontal distance from the span's tower line, metres.
    pub max_across_m: f64,
    /// Largest sag as a fraction of the span length (the lower edge of the height window).
    pub max_sag_fraction: f64,
    /// Slack above the highest attachment chord and below the most sagged curve, metres.
    pub height_margin_m: f64,
    /// No spacer lies this close (along the span) to a tower: what is there is tower steel, insulator
    /// strings, clamps and dampers, metres (0 = no such zone).
    pub tower_clearance_m: f64,
}

impl Default for CorridorGate {
    fn default() -> Self {
        Self {
            margin_m: 10.0,
            max_across_m: 15.0,
            max_sag_fraction: 0.08,
            height_margin_m: 2.0,
            tower_clearance_m: 0.0,
        }
    }
}

impl SpanCoord {
    /// Whether the point lies at least `clearance_m` (along the span) from both of its towers.
    pub fn clear_of_towers(&self, clearance_m: f64) -> bool {
        self.along_m.abs() >= clearance_m && (self.length_m - self.along_m).abs() >= clearance_m
    }
}

/// Why a ledger could not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LedgerError {
    /// The CSV header is not the contract's.
    #[error(
        "bad ledger header {found:?}: expected tower_id,lat_deg,lon_deg,ground_h_m[,attach_heights_m]"
    )]
    BadHeader {
        /// The header line found.
        found: String,
    },
    /// A row has the wrong number of fields or an unterminated quote.
    #[error("line {line}: {reason}")]
    BadRow {
        /// 1-based line number (or feature index for GeoJSON).
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// A number did not parse or is out of range.
    #[error("line {line}: bad value {value:?} for {field}")]
    BadValue {
        /// 1-based line number (or feature index).
        line: usize,
        /// Field name.
        field: &'static str,
        /// The text found.
        value: String,
    },
    /// Two towers share an id.
    #[error("duplicated tower id {id:?}")]
    DuplicateId {
        /// The id.
        id: String,
    },
    /// Not valid GeoJSON, or not a FeatureCollection of Points.
    #[error("geojson: {0}")]
    GeoJson(String),
}

/// Split one CSV line into fields, honouring double quotes (`""` inside quotes is a literal quote).
fn split_csv_line(line: &str, line_no: usize) -> Result<Vec<String>, LedgerError> {
    let mut fields = Vec::new();
    let mut cur = String::new();
    let mut in_quotes = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, in_quotes) {
            ('"', true) if chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            ('"', _) => in_quotes = !in_quotes,
            (',', false) => fields.push(std::mem::take(&mut cur)),
            (c, _) => cur.push(c),
        }
    }
    if in_quotes {
        return Err(LedgerError::BadRow {
            line: line_no,
            reason: "unterminated quote".into(),
        });
    }
    fields.push(cur);
    Ok(fields)
}

fn parse_f64(text: &str, line: usize, field: &'static str) -> Result<f64, LedgerError> {
    let v: f64 = text.trim().parse().map_err(|_| LedgerError::BadValue {
        line,
        field,
        value: text.to_string(),
    })?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(LedgerError::BadValue {
            line,
            field,
            value: text.to_string(),
        })
    }
}

/// Parse `"L:32.0;M:32.0;R:32.0"` (quotes already removed). Empty → no heights.
pub fn parse_attach_heights(text: &str, line: usize) -> Result<Vec<(String, f64)>, LedgerError> {
    let text = text.trim();
    if text.is_empty() {
        return Ok(Vec::new());
    }
    let mut out = Vec::new();
    for item in text.split(';').map(str::trim).filter(|s| !s.is_empty()) {
        let (phase, h) = item.split_once(':').ok_or_else(|| LedgerError::BadValue {
            line,
            field: "attach_heights_m",
            value: item.to_string(),
        })?;
        let h = parse_f64(h, line, "attach_heights_m")?;
        if h < 0.0 {
            return Err(LedgerError::BadValue {
                line,
                field: "attach_heights_m",
                value: item.to_string(),
            });
        }
        out.push((phase.trim().to_string(), h));
    }
    Ok(out)
}

fn make_tower(
    id: &str,
    lat: f64,
    lon: f64,
    h: f64,
    attach: Vec<(String, f64)>,
    line: usize,
) -> Result<Tower, LedgerError> {
    let id = id.trim();
    if id.is_empty() {
        return Err(LedgerError::BadValue {
            line,
            field: "tower_id",
            value: String::new(),
        });
    }
    let ground = Geodetic::new(lat, lon, h).ok_or_else(|| LedgerError::BadValue {
        line,
        field: "lat_deg/lon_deg",
        value: format!("{lat},{lon}"),
    })?;
    Ok(Tower {
        id: id.to_string(),
        ground,
        attach_heights_m: attach,
    })
}

impl TowerLedger {
    /// Parse the contract's CSV text.
    pub fn from_csv(text: &str) -> Result<Self, LedgerError> {
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim_end_matches('\r')))
            .filter(|(_, l)| !l.trim().is_empty());
        let (header_no, header) = lines.next().ok_or_else(|| LedgerError::BadHeader {
            found: String::new(),
        })?;
        let header_fields: Vec<String> =
            split_csv_line(header.trim_start_matches('\u{feff}'), header_no)?
                .into_iter()
                .map(|s| s.trim().to_string())
                .collect();
        let expected = ["tower_id", "lat_deg", "lon_deg", "ground_h_m"];
        let ok = header_fields.len() >= 4
            && header_fields.len() <= 5
            && header_fields.iter().zip(expected).all(|(a, b)| a == b)
            && (header_fields.len() == 4 || header_fields[4] == "attach_heights_m");
        if !ok {
            return Err(LedgerError::BadHeader {
                found: header.to_string(),
            });
        }
        let mut towers = Vec::new();
        for (line_no, line) in lines {
            let f = split_csv_line(line, line_no)?;
            if f.len() < 4 || f.len() > 5 {
                return Err(LedgerError::BadRow {
                    line: line_no,
                    reason: format!("{} fields", f.len()),
                });
            }
            let lat = parse_f64(&f[1], line_no, "lat_deg")?;
            let lon = parse_f64(&f[2], line_no, "lon_deg")?;
            let h = parse_f64(&f[3], line_no, "ground_h_m")?;
            let attach = match f.get(4) {
                Some(s) => parse_attach_heights(s, line_no)?,
                None => Vec::new(),
            };
            towers.push(make_tower(&f[0], lat, lon, h, attach, line_no)?);
        }
        let ledger = Self { towers };
        ledger.check_unique()?;
        Ok(ledger)
    }

    /// Parse a GeoJSON FeatureCollection of Point features with properties `tower_id`, `ground_h_m` and
    /// optionally `attach_heights_m` (the CSV string form, or an object `{phase: height}` in order). The point's
    /// coordinates are `[lon, lat]` or `[lon, lat, h]`; `ground_h_m` wins over a third coordinate.
    pub fn from_geojson(text: &str) -> Result<Self, LedgerError> {
        let v: serde_json::Value =
            serde_json::from_str(text).map_err(|e| LedgerError::GeoJson(e.to_string()))?;
        let features = v
            .get("features")
            .and_then(|f| f.as_array())
            .ok_or_else(|| LedgerError::GeoJson("no features array".into()))?;
        let mut towers = Vec::new();
        for (i, feat) in features.iter().enumerate() {
            let line = i + 1;
            let geom = feat.get("geometry");
            if geom.and_then(|g| g.get("type")).and_then(|t| t.as_str()) != Some("Point") {
                return Err(LedgerError::GeoJson(format!("feature {line}: not a Point")));
            }
            let coords = geom
                .and_then(|g| g.get("coordinates"))
                .and_then(|c| c.as_array())
                .filter(|c| c.len() >= 2)
                .ok_or_else(|| LedgerError::GeoJson(format!("feature {line}: bad coordinates")))?;
            let num = |x: &serde_json::Value, field| {
                x.as_f64()
                    .filter(|v| v.is_finite())
                    .ok_or(LedgerError::BadValue {
                        line,
                        field,
                        value: x.to_string(),
                    })
            };
            let lon = num(&coords[0], "lon_deg")?;
            let lat = num(&coords[1], "lat_deg")?;
            let props = feat.get("properties");
            let prop = |k: &str| props.and_then(|p| p.get(k));
            let id = match prop("tower_id") {
                Some(serde_json::Value::String(s)) => s.clone(),
                Some(serde_json::Value::Number(n)) => n.to_string(),
                _ => {
                    return Err(LedgerError::BadValue {
                        line,
                        field: "tower_id",
                        value: String::new(),
                    });
                }
            };
            let h = match (prop("ground_h_m"), coords.get(2)) {
                (Some(x), _) => num(x, "ground_h_m")?,
                (None, Some(x)) => num(x, "ground_h_m")?,
                (None, None) => {
                    return Err(LedgerError::BadValue {
                        line,
                        field: "ground_h_m",
                        value: String::new(),
                    });
                }
            };
            let attach = match prop("attach_heights_m") {
                None | Some(serde_json::Value::Null) => Vec::new(),
                Some(serde_json::Value::String(s)) => parse_attach_heights(s, line)?,
                Some(serde_json::Value::Object(map)) => {
                    let mut out = Vec::new();
                    for (k, x) in map {
                        out.push((k.clone(), num(x, "attach_heights_m")?));
                    }
                    out
                }
                Some(other) => {
                    return Err(LedgerError::BadValue {
                        line,
                        field: "attach_heights_m",
                        value: other.to_string(),
                    });
                }
            };
            towers.push(make_tower(&id, lat, lon, h, attach, line)?);
        }
        let ledger = Self { towers };
        ledger.check_unique()?;
        Ok(ledger)
    }

    /// CSV or GeoJSON, chosen by the first non-blank character (`{` → GeoJSON).
    pub fn parse(text: &str) -> Result<Self, LedgerError> {
        if text.trim_start().starts_with('{') {
            Self::from_geojson(text)
        } else {
            Self::from_csv(text)
        }
    }

    fn check_unique(&self) -> Result<(), LedgerError> {
        let mut ids: Vec<&str> = self.towers.iter().map(|t| t.id.as_str()).collect();
        ids.sort_unstable();
        match ids.windows(2).find(|w| w[0] == w[1]) {
            Some(w) => Err(LedgerError::DuplicateId {
                id: w[0].to_string(),
            }),
            None => Ok(()),
        }
    }

    /// The ledger in the ENU frame `frame`.
    pub fn to_enu(&self, frame: &LocalFrame) -> LedgerEnu {
        LedgerEnu {
            towers: self
                .towers
                .iter()
                .map(|t| TowerEnu {
                    id: t.id.clone(),
                    ground_m: frame.to_enu(&t.ground),
                    attach_heights_m: t.attach_heights_m.clone(),
                })
                .collect(),
        }
    }
}

impl LedgerEnu {
    /// Number of spans (towers − 1, or 0).
    pub fn n_spans(&self) -> usize {
        self.towers.len().saturating_sub(1)
    }

    /// The two towers of span `span` (from 1).
    pub fn span_towers(&self, span: usize) -> Option<(&TowerEnu, &TowerEnu)> {
        if span == 0 || span >= self.towers.len() {
            return None;
        }
        Some((&self.towers[span - 1], &self.towers[span]))
    }

    /// Horizontal unit direction from the first to the second tower of a span, and its horizontal length.
    /// `None` for an unknown span or two towers at the same place.
    pub fn span_axis(&self, span: usize) -> Option<(Vector2<f64>, f64)> {
        let (a, b) = self.span_towers(span)?;
        let d = (b.ground_m - a.ground_m).xy();
        let len = d.norm();
        (len > 1e-6).then(|| (d / len, len))
    }

    /// Coordinates of `p_m` relative to span `span`.
    pub fn span_coord(&self, span: usize, p_m: &Vector3<f64>) -> Option<SpanCoord> {
        let (a, _) = self.span_towers(span)?;
        let (dir, length_m) = self.span_axis(span)?;
        let rel = (p_m - a.ground_m).xy();
        let right = Vector2::new(dir.y, -dir.x);
        Some(SpanCoord {
            span,
            along_m: rel.dot(&dir),
            across_m: rel.dot(&right),
            length_m,
        })
    }

    /// The span a point belongs to: the span whose extent (with `margin_m` beyond each tower) contains the
    /// point's along-span coordinate and whose line is closest horizontally. `None` if no span is within
    /// `max_across_m`.
    pub fn assign_span(
        &self,
        p_m: &Vector3<f64>,
        margin_m: f64,
        max_across_m: f64,
    ) -> Option<SpanCoord> {
        (1..=self.n_spans())
            .filter_map(|s| self.span_coord(s, p_m))
            .filter(|c| c.along_m >= -margin_m && c.along_m <= c.length_m + margin_m)
            .filter(|c| c.across_m.abs() <= max_across_m)
            .min_by(|x, y| x.across_m.abs().total_cmp(&y.across_m.abs()))
    }

    /// The attachment heights (ENU up) of each phase of span `span` at its two towers, `(at the first, at the
    /// second)`, in the first tower's order: the same phase at the second tower by name, else by position,
    /// else the first tower's attachment height above the second tower's ground. `None` when the span does not
    /// exist or either tower lists no attachment height.
    pub fn phase_attachments_z(&self, span: usize) -> Option<Vec<(f64, f64)>> {
        let (a, b) = self.span_towers(span)?;
        if a.attach_heights_m.is_empty() || b.attach_heights_m.is_empty() {
            return None;
        }
        Some(
            a.attach_heights_m
                .iter()
                .enumerate()
                .map(|(i, (name, ha))| {
                    let hb = b
                        .attach_heights_m
                        .iter()
                        .find(|(n, _)| n == name)
                        .or_else(|| b.attach_heights_m.get(i))
                        .map_or(*ha, |(_, h)| *h);
                    (a.ground_m.z + ha, b.ground_m.z + hb)
                })
                .collect(),
        )
    }

    /// Vertical window `(low_m, high_m)` (ENU up) a conductor of span `span` can occupy at `along_m` from its
    /// first tower, from the ledger's attachment heights: from `margin_m` above the highest phase's
    /// attachment chord down to `margin_m` below the lowest phase's chord sagged by `max_sag_fraction` of the
    /// span length at mid-span (a parabola through the attachments). `None` when either tower lists no
    /// attachment height (the window is unknown) or the span does not exist.
    pub fn height_window_m(
        &self,
        span: usize,
        along_m: f64,
        max_sag_fraction: f64,
        margin_m: f64,
    ) -> Option<(f64, f64)> {
        let phases = self.phase_attachments_z(span)?;
        let (_, length_m) = self.span_axis(span)?;
        let u = (along_m / length_m).clamp(0.0, 1.0);
        let (mut low, mut high) = (f64::INFINITY, f64::NEG_INFINITY);
        for (za, zb) in phases {
            let c = za * (1.0 - u) + zb * u;
            high = high.max(c);
            low = low.min(c - 4.0 * max_sag_fraction * length_m * u * (1.0 - u));
        }
        Some((low - margin_m, high + margin_m))
    }

    /// The attachment chord a conductor through `p_m` hangs from in span `span`: of the ledger's phases, the
    /// one whose chord at `p_m`'s station is the lowest above it (else the highest), through the two towers'
    /// attachment heights and at `p_m`'s offset across the span. Returns the chord's ends at the two towers;
    /// `None` when the span does not exist or a tower lists no attachment height.
    pub fn chord_above(
        &self,
        span: usize,
        p_m: &Vector3<f64>,
    ) -> Option<(Vector3<f64>, Vector3<f64>)> {
        let (a, b) = self.span_towers(span)?;
        let phases = self.phase_attachments_z(span)?;
        let (dir, length_m) = self.span_axis(span)?;
        let coord = self.span_coord(span, p_m)?;
        let u = (coord.along_m / length_m).clamp(0.0, 1.0);
        let right = Vector2::new(dir.y, -dir.x) * coord.across_m;
        let (above, below): (Vec<_>, Vec<_>) = phases
            .into_iter()
            .map(|(za, zb)| (za, zb, za * (1.0 - u) + zb * u))
            .partition(|h| h.2 >= p_m.z);
        let (za, zb, _) = match above.iter().min_by(|x, y| x.2.total_cmp(&y.2)) {
            Some(h) => *h,
            None => *below.iter().max_by(|x, y| x.2.total_cmp(&y.2))?,
        };
        let end = |t: &TowerEnu, z: f64| {
            let xy = t.ground_m.xy() + right;
            Vector3::new(xy.x, xy.y, z)
        };
        Some((end(a, za), end(b, zb)))
    }

    /// The span whose physical corridor contains `p_m` ([`CorridorGate`]): within the span's extent (plus the
    /// margin), horizontally near its tower line and, where the ledger has attachment heights, inside the
    /// [`LedgerEnu::height_window_m`]. Of several, the horizontally closest.
    pub fn corridor_coord(&self, p_m: &Vector3<f64>, gate: &CorridorGate) -> Option<SpanCoord> {
        (1..=self.n_spans())
            .filter_map(|s| self.span_coord(s, p_m))
            .filter(|c| c.along_m >= -gate.margin_m && c.along_m <= c.length_m + gate.margin_m)
            .filter(|c| c.clear_of_towers(gate.tower_clearance_m))
            .filter(|c| c.across_m.abs() <= gate.max_across_m)
            .filter(|c| {
                self.height_window_m(
                    c.span,
                    c.along_m,
                    gate.max_sag_fraction,
                    gate.height_margin_m,
                )
                .is_none_or(|(lo, hi)| p_m.z >= lo && p_m.z <= hi)
            })
            .min_by(|x, y| x.across_m.abs().total_cmp(&y.across_m.abs()))
    }

    /// Horizontal distance along the whole line (the polyline of towers) of the point's projection onto the
    /// nearest span, metres; used to order cameras along the line.
    pub fn chainage_m(&self, p_m: &Vector3<f64>) -> f64 {
        let mut offset = 0.0;
        let mut best = (f64::INFINITY, 0.0);
        for s in 1..=self.n_spans() {
            if let Some(c) = self.span_coord(s, p_m) {
                let along = c.along_m.clamp(0.0, c.length_m);
                let outside = c.along_m - along;
                let dist2 = c.across_m * c.across_m + outside * outside;
                if dist2 < best.0 {
                    best = (dist2, offset + c.along_m);
                }
                offset += c.length_m;
            }
        }
        best.1
    }

    /// Phase names of a span, left to right (from its first tower's attachment list).
    pub fn phase_names(&self, span: usize) -> Vec<String> {
        self.span_towers(span)
            .map(|(a, _)| a.attach_heights_m.iter().map(|(p, _)| p.clone()).collect())
            .unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CSV: &str = "tower_id,lat_deg,lon_deg,ground_h_m,attach_heights_m\n\
        T1,30.0,114.0,50.0,\"L:32.0;M:32.0;R:32.0\"\n\
        T2,30.0,114.004,52.5,\"L:30;M:30;R:30\"\n\
        T3,30.003,114.008,49.0,\n";

    #[test]
    fn csv_round_trip_and_spans() {
        let ledger = TowerLedger::from_csv(CSV).unwrap();
        assert_eq!(ledger.towers.len(), 3);
        assert_eq!(
            ledger.towers[0].attach_heights_m[1],
            ("M".to_string(), 32.0)
        );
        assert!(ledger.towers[2].attach_heights_m.is_empty());
        let frame = LocalFrame::new(ledger.towers[0].ground);
        let enu = ledger.to_enu(&frame);
        assert_eq!(enu.n_spans(), 2);
        let (dir, len) = enu.span_axis(1).unwrap();
        assert!(
            (dir.x - 1.0).abs() < 1e-3 && (len - 385.8).abs() < 2.0,
            "{dir:?} {len}"
        );
        // A point 10 m to the south of span 1's middle is on its right (looking east).
        let p = Vector3::new(len / 2.0, -10.0, 80.0);
        let c = enu.assign_span(&p, 5.0, 30.0).unwrap();
        assert_eq!(c.span, 1);
        assert!((c.across_m - 10.0).abs() < 0.1 && (c.along_m - len / 2.0).abs() < 0.1);
        assert_eq!(enu.phase_names(1), vec!["L", "M", "R"]);
        assert!(
            enu.assign_span(&Vector3::new(len / 2.0, 200.0, 0.0), 5.0, 30.0)
                .is_none()
        );
    }

    #[test]
    fn corridor_height_window_follows_the_attachments() {
        let tower = |x: f64, z: f64, h: &[(&str, f64)]| TowerEnu {
            id: format!("T{x}"),
            ground_m: Vector3::new(x, 0.0, z),
            attach_heights_m: h.iter().map(|(n, v)| ((*n).to_owned(), *v)).collect(),
        };
        let enu = LedgerEnu {
            towers: vec![
                tower(0.0, 0.0, &[("L", 30.0), ("R", 32.0)]),
                tower(400.0, 40.0, &[("L", 30.0), ("R", 32.0)]),
                tower(800.0, 40.0, &[]),
            ],
        };
        // Mid-span 1: chords at 50 (L) and 52 (R); lowest allowed 50 − 0.08·400 = 18; 2 m margins.
        let (lo, hi) = enu.height_window_m(1, 200.0, 0.08, 2.0).unwrap();
        assert!(
            (lo - 16.0).abs() < 1e-9 && (hi - 54.0).abs() < 1e-9,
            "{lo} {hi}"
        );
        // At the towers the window closes on the attachments.
        let (lo, hi) = enu.height_window_m(1, 0.0, 0.08, 2.0).unwrap();
        assert!(
            (lo - 28.0).abs() < 1e-9 && (hi - 34.0).abs() < 1e-9,
            "{lo} {hi}"
        );
        // Span 2's far tower lists no heights: no window, only the plan gates apply.
        assert_eq!(enu.height_window_m(2, 100.0, 0.08, 2.0), None);
        // The chord a conductor hangs from: the lowest above the point (L, 50 at mid-span), at its offset
        // across the span (the line runs +x, so right is −y); above every chord, the highest (R).
        let p = Vector3::new(200.0, -3.0, 41.0);
        let (a, b) = enu.chord_above(1, &p).unwrap();
        assert!((a - Vector3::new(0.0, -3.0, 30.0)).norm() < 1e-9, "{a}");
        assert!((b - Vector3::new(400.0, -3.0, 70.0)).norm() < 1e-9, "{b}");
        let (a, _) = enu.chord_above(1, &Vector3::new(200.0, 0.0, 51.0)).unwrap();
        assert!((a.z - 32.0).abs() < 1e-9);
        let (a, _) = enu.chord_above(1, &Vector3::new(200.0, 0.0, 60.0)).unwrap();
        assert!((a.z - 32.0).abs() < 1e-9);
        assert_eq!(enu.chord_above(2, &p), None);
        assert_eq!(enu.chord_above(3, &p), None);
        let gate = CorridorGate::default();
        assert_eq!(
            enu.corridor_coord(&Vector3::new(200.0, 0.0, 40.0), &gate)
                .map(|c| c.span),
            Some(1)
        );
        // Below the most sagged conductor (a ground clutter ghost) or above the chords: rejected.
        assert_eq!(
            enu.corridor_coord(&Vector3::new(200.0, 0.0, 10.0), &gate),
            None
        );
        assert_eq!(
            enu.corridor_coord(&Vector3::new(200.0, 0.0, 60.0), &gate),
            None
        );
        assert_eq!(
            enu.corridor_coord(&Vector3::new(600.0, 0.0, -100.0), &gate)
                .map(|c| c.span),
            Some(2)
        );
        // Tower clearance: at attachment height 4 m from tower 1 (its steel, insulators, dampers) is
        // rejected with a 10 m clearance, 15 m from it is kept; without a clearance both pass.
        let near = Vector3::new(4.0, 0.0, 30.5);
        let clear = Vector3::new(15.0, 0.0, 30.5);
        let zone = CorridorGate {
            tower_clearance_m: 10.0,
            ..gate
        };
        assert_eq!(enu.corridor_coord(&near, &zone), None);
        assert_eq!(enu.corridor_coord(&clear, &zone).map(|c| c.span), Some(1));
        assert_eq!(enu.corridor_coord(&near, &gate).map(|c| c.span), Some(1));
        // The far end of span 1 is tower 2 (along 400 m), also cleared.
        assert_eq!(
            enu.corridor_coord(&Vector3::new(395.0, 0.0, 70.5), &zone)
                .map(|c| c.span),
            None
        );
    }

    #[test]
    fn bad_csv_is_rejected() {
        assert!(matches!(
            TowerLedger::from_csv("id,lat\nT1,1"),
            Err(LedgerError::BadHeader { .. })
        ));
        let dup = "tower_id,lat_deg,lon_deg,ground_h_m\nT1,30,114,5\nT1,30,114.1,5\n";
        assert!(matches!(
            TowerLedger::from_csv(dup),
            Err(LedgerError::DuplicateId { .. })
        ));
        let nan = "tower_id,lat_deg,lon_deg,ground_h_m\nT1,NaN,114,5\n";
        assert!(matches!(
            TowerLedger::from_csv(nan),
            Err(LedgerError::BadValue { .. })
        ));
        let quote = "tower_id,lat_deg,lon_deg,ground_h_m,attach_heights_m\nT1,30,114,5,\"L:3\n";
        assert!(matches!(
            TowerLedger::from_csv(quote),
            Err(LedgerError::BadRow { .. })
        ));
        let lat = "tower_id,lat_deg,lon_deg,ground_h_m\nT1,95,114,5\n";
        assert!(TowerLedger::from_csv(lat).is_err());
        let empty = "tower_id,lat_deg,lon_deg,ground_h_m\n";
        let ledger = TowerLedger::from_csv(empty).unwrap();
        assert_eq!(ledger.towers.len(), 0);
    }

    #[test]
    fn geojson_matches_csv() {
        let gj = r#"{"type":"FeatureCollection","features":[
          {"type":"Feature","geometry":{"type":"Point","coordinates":[114.0,30.0]},
           "properties":{"tower_id":"T1","ground_h_m":50.0,"attach_heights_m":"L:32.0;M:32.0;R:32.0"}},
          {"type":"Feature","geometry":{"type":"Point","coordinates":[114.004,30.0,52.5]},
           "properties":{"tower_id":"T2","attach_heights_m":"L:30;M:30;R:30"}},
          {"type":"Feature","geometry":{"type":"Point","coordinates":[114.008,30.003]},
           "properties":{"tower_id":"T3","ground_h_m":49.0}}]}"#;
        let a = TowerLedger::parse(gj).unwrap();
        let b = TowerLedger::parse(CSV).unwrap();
        assert_eq!(a, b);
        assert!(
            TowerLedger::from_geojson("{\"features\":[{\"geometry\":{\"type\":\"Line\"}}]}")
                .is_err()
        );
        assert!(TowerLedger::from_geojson("not json").is_err());
    }
}
