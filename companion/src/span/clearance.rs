//! Ground model and conductor-to-ground clearance.
//!
//! The ground model is a set of ENU points (the sim's `terrain.csv` grid of contract 2 converted into the
//! session frame, or a user's point file). Heights are interpolated by a distance-weighted least-squares plane
//! through the nearest points (exact on planar ground, smooth elsewhere); a query farther than
//! `max_gap_m` from every point has no ground.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Matrix3, Vector3};
use sagscope_protocol::geodesy::{Geodetic, LocalFrame};

use super::curve::Curve;
use super::plane::ConductorPlane;
use super::types::ClearanceResult;

/// Why a ground model could not be read.
#[derive(Debug, thiserror::Error)]
pub enum GroundError {
    /// The file could not be read.
    #[error("reading {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The header is not one of the supported ones.
    #[error("unsupported header {header:?} (want lat_deg,lon_deg,h_m or e_m,n_m,u_m)")]
    Header {
        /// What was found.
        header: String,
    },
    /// A row could not be parsed.
    #[error("line {line}: {reason}")]
    Row {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// No points.
    #[error("ground model has no points")]
    Empty,
}

/// A scattered-point ground model in the session's ENU frame.
#[derive(Debug, Clone)]
pub struct GroundModel {
    points: Vec<Vector3<f64>>,
    cell_m: f64,
    grid: HashMap<(i64, i64), Vec<usize>>,
    /// Queries farther than this from all points have no ground, m.
    pub max_gap_m: f64,
}

impl GroundModel {
    /// Build from ENU points. The search cell and the gap limit follow the median point spacing.
    pub fn from_enu_points(points: Vec<Vector3<f64>>) -> Result<Self, GroundError> {
        let points: Vec<Vector3<f64>> = points
            .into_iter()
            .filter(|p| p.iter().all(|v| v.is_finite()))
            .collect();
        if points.is_empty() {
            return Err(GroundError::Empty);
        }
        let (min, max) = points.iter().fold(
            (Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN)),
            |(a, b), p| (a.inf(p), b.sup(p)),
        );
        let area = ((max.x - min.x) * (max.y - min.y)).max(1.0);
        let spacing = (area / points.len() as f64).sqrt().max(0.1);
        let cell_m = 2.0 * spacing;
        let mut grid: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
        for (i, p) in points.iter().enumerate() {
            grid.entry(cell_of(p.x, p.y, cell_m)).or_default().push(i);
        }
        Ok(Self {
            points,
            cell_m,
            grid,
            max_gap_m: 3.0 * spacing,
        })
    }

    /// Read contract 2's `lat_deg,lon_deg,h_m` CSV (converted with `frame`) or an `e_m,n_m,u_m` ENU point file.
    pub fn from_csv(path: &Path, frame: &LocalFrame) -> Result<Self, GroundError> {
        let text = std::fs::read_to_string(path).map_err(|source| GroundError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_csv_str(&text, frame)
    }

    /// As [`GroundModel::from_csv`], from text.
    pub fn from_csv_str(text: &str, frame: &LocalFrame) -> Result<Self, GroundError> {
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty());
        let (_, header) = lines.next().ok_or(GroundError::Empty)?;
        let cols: Vec<String> = header.split(',').map(|c| c.trim().to_lowercase()).collect();
        let idx = |name: &str| cols.iter().position(|c| c == name);
        let geodetic = match (idx("lat_deg"), idx("lon_deg"), idx("h_m")) {
            (Some(a), Some(b), Some(c)) => Some((a, b, c)),
            _ => None,
        };
        let enu = match (idx("e_m"), idx("n_m"), idx("u_m")) {
            (Some(a), Some(b), Some(c)) => Some((a, b, c)),
            _ => None,
        };
        let (cols3, is_geo) = match (geodetic, enu) {
            (Some(g), _) => (g, true),
            (None, Some(e)) => (e, false),
            _ => {
                return Err(GroundError::Header {
                    header: header.to_owned(),
                });
            }
        };
        let mut points = Vec::new();
        for (i, line) in lines {
            let f: Vec<&str> = line.split(',').map(str::trim).collect();
            let get = |k: usize| -> Result<f64, GroundError> {
                f.get(k)
                    .and_then(|s| s.parse::<f64>().ok())
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| GroundError::Row {
                        line: i + 1,
                        reason: format!("column {} missing or not a number", k + 1),
                    })
            };
            let (a, b, c) = (get(cols3.0)?, get(cols3.1)?, get(cols3.2)?);
            if is_geo {
                let g = Geodetic::new(a, b, c).ok_or_else(|| GroundError::Row {
                    line: i + 1,
                    reason: "latitude/longitude out of range".to_owned(),
                })?;
                points.push(frame.to_enu(&g));
            } else {
                points.push(Vector3::new(a, b, c));
            }
        }
        Self::from_enu_points(points)
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether there are no points (never true for a constructed model).
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Ground height (ENU up) at (east, north), or `None` outside the model.
    pub fn height_at(&self, e_m: f64, n_m: f64) -> Option<f64> {
        let (ci, cj) = cell_of(e_m, n_m, self.cell_m);
        let mut near: Vec<(f64, usize)> = Vec::new();
        for di in -1..=1 {
            for dj in -1..=1 {
                if let Some(v) = self
                    .grid
                    .get(&(ci.saturating_add(di), cj.saturating_add(dj)))
                {
                    for &k in v {
                        let p = &self.points[k];
                        let d2 = (p.x - e_m).powi(2) + (p.y - n_m).powi(2);
                        near.push((d2, k));
                    }
                }
            }
        }
        near.sort_by(|a, b| a.0.total_cmp(&b.0));
        let first = *near.first()?;
        if first.0.sqrt() > self.max_gap_m {
            return None;
        }
        near.truncate(8);
        if near.len() < 3 {
            return Some(self.points[first.1].z);
        }
        // Weighted plane z = h + gx·dx + gy·dy about the query.
        let mut ata = Matrix3::zeros();
        let mut atb = Vector3::zeros();
        for &(d2, k) in &near {
            let p = &self.points[k];
            let w = 1.0 / (d2 + 1e-6 * self.cell_m * self.cell_m);
            let a = Vector3::new(1.0, p.x - e_m, p.y - n_m);
            ata += w * a * a.transpose();
            atb += w * p.z * a;
        }
        match ata.try_inverse() {
            Some(inv) => Some((inv * atb)[0]),
            None => {
                let wsum: f64 = near.iter().map(|(d2, _)| 1.0 / (d2 + 1e-9)).sum();
                Some(
                    near.iter()
                        .map(|(d2, k)| self.points[*k].z / (d2 + 1e-9))
                        .sum::<f64>()
                        / wsum,
                )
            }
        }
    }
}

fn cell_of(e: f64, n: f64, cell: f64) -> (i64, i64) {
    ((e / cell).floor() as i64, (n / cell).floor() as i64)
}

/// Minimum vertical clearance of `curve` (in `plane`'s 2D frame) over [xa, xb] to `ground`, sampled at
/// `samples` stations; `None` when the ground model covers none of them.
pub fn clearance(
    curve: &Curve,
    plane: &ConductorPlane,
    xa_m: f64,
    xb_m: f64,
    ground: &GroundModel,
    samples: usize,
) -> Option<ClearanceResult> {
    let n = samples.max(2);
    let mut profile = Vec::with_capacity(n);
    let mut best: Option<(f64, f64, Vector3<f64>, f64)> = None;
    for i in 0..n {
        let x = xa_m + (xb_m - xa_m) * i as f64 / (n - 1) as f64;
        let p = plane.to_enu(x, curve.eval(x));
        let Some(g) = ground.height_at(p.x, p.y) else {
            continue;
        };
        profile.push([x, g]);
        let c = p.z - g;
        if best.is_none_or(|b| c < b.0) {
            best = Some((c, x, p, g));
        }
    }
    let (c, x, p, g) = best?;
    Some(ClearanceResult {
        min_clearance_m: c,
        at_x_m: x,
        conductor_enu_m: p.into(),
        ground_up_m: g,
        ground_profile: profile,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn planar_ground_is_interpolated_exactly_and_gaps_are_none() {
        let mut pts = Vec::new();
        for i in 0..41 {
            for j in 0..11 {
                let (e, n) = (i as f64 * 10.0, j as f64 * 10.0 - 50.0);
                pts.push(Vector3::new(e, n, 5.0 + 0.02 * e - 0.01 * n));
            }
        }
        let g = GroundModel::from_enu_points(pts).unwrap();
        for (e, n) in [(3.3, 1.0), (201.7, -33.0), (399.0, 49.0)] {
            let h = g.height_at(e, n).unwrap();
            assert!(
                (h - (5.0 + 0.02 * e - 0.01 * n)).abs() < 1e-9,
                "{e},{n}: {h}"
            );
        }
        assert!(g.height_at(700.0, 0.0).is_none());
    }

    #[test]
    fn csv_headers_and_bad_rows() {
        let frame = LocalFrame::new(Geodetic::new(30.0, 114.0, 20.0).unwrap());
        let enu = "e_m,n_m,u_m\n0,0,1\n10,0,2\n0,10,3\n10,10,4\n";
        assert_eq!(GroundModel::from_csv_str(enu, &frame).unwrap().len(), 4);
        let geo = "lat_deg,lon_deg,h_m\n30.0,114.0,20.0\n30.0001,114.0,21.0\n";
        let g = GroundModel::from_csv_str(geo, &frame).unwrap();
        assert!((g.height_at(0.0, 0.0).unwrap() - 0.0).abs() < 0.01);
        assert!(matches!(
            GroundModel::from_csv_str("x,y\n1,2\n", &frame),
            Err(GroundError::Header { .. })
        ));
        assert!(matches!(
            GroundModel::from_csv_str("e_m,n_m,u_m\n1,2\n", &frame),
            Err(GroundError::Row { line: 2, .. })
        ));
        assert!(matches!(
            GroundModel::from_csv_str("lat_deg,lon_deg,h_m\n95,0,0\n", &frame),
            Err(GroundError::Row { .. })
        ));
    }
}
