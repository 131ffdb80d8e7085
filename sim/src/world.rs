//! The simulated world built from a scenario: towers, bundled conductors on exact catenaries, spacers, ground
//! wires and terrain, all in the scenario's local ENU frame (metres).

use nalgebra::{Rotation3, Unit, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sagscope_protocol::geodesy::{Geodetic, LocalFrame};

use crate::catenary::{Catenary, CatenaryError, SagTruth};
use crate::scenario::{Scenario, ScenarioError, WindSpec};
use crate::terrain::Terrain;

/// Sub-conductor offsets in the bundle cross-section, as (right, up) metres: the ground's layout, one
/// definition for the world and its survey.
pub use sagscope_companion::curves::bundle_offsets;

/// Why a world could not be built.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// The scenario is invalid.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// A span's catenary is impossible.
    #[error("span {span} phase {phase}: {source}")]
    Catenary {
        /// Span index from 1.
        span: usize,
        /// Phase name.
        phase: String,
        /// The catenary error.
        source: CatenaryError,
    },
}

/// A tower of the line.
#[derive(Debug, Clone, PartialEq)]
pub struct Tower {
    /// Ledger id.
    pub id: String,
    /// Ground point at the tower base (ENU).
    pub base_enu: Vector3<f64>,
    /// Horizontal unit vector along the cross-arm, pointing to the right of the line direction.
    pub crossarm_right: Vector3<f64>,
    /// Horizontal unit vector of the line direction (bisector at angle towers).
    pub along: Vector3<f64>,
    /// Attachment heights above the ground per phase, in phase order.
    pub attach_heights_m: Vec<(String, f64)>,
    /// Height of the tower top above the ground.
    pub top_h_m: f64,
}

/// One spacer.
#[derive(Debug, Clone, PartialEq)]
pub struct Spacer {
    /// Instance id, unique in the world, from 1.
    pub instance_id: u16,
    /// Span index from 1.
    pub span: usize,
    /// Phase name.
    pub phase: String,
    /// Index within the span and phase, from 0 at tower A.
    pub index: usize,
    /// Horizontal station from support A, metres.
    pub x_m: f64,
    /// Geometric centre (the point the ground triangulates), ENU, in still air.
    pub centre_enu: Vector3<f64>,
    /// Unit tangent of the bundle at the spacer.
    pub tangent: Vector3<f64>,
    /// Clamp positions relative to the centre (one per sub-conductor), ENU.
    pub clamp_offsets: Vec<Vector3<f64>>,
}

/// A wire over one span: either a phase's bundle centre or a ground wire.
#[derive(Debug, Clone, PartialEq)]
pub struct WireSpan {
    /// Attachment at tower A (bundle centre), ENU.
    pub a_enu: Vector3<f64>,
    /// Attachment at tower B, ENU.
    pub b_enu: Vector3<f64>,
    /// Horizontal unit vector A→B.
    pub u: Vector3<f64>,
    /// Horizontal unit vector to the right of `u`.
    pub v: Vector3<f64>,
    /// The exact catenary in the span's vertical plane.
    pub catenary: Catenary,
    /// Offsets of the sub-conductors from the centre, ENU (one zero offset for a single wire).
    pub offsets: Vec<Vector3<f64>>,
    /// Diameter of each (sub-)conductor, metres.
    pub diameter_m: f64,
}

impl WireSpan {
    /// Point of the centre curve at horizontal station `x_m`, with the conductor plane swung by `swing_rad`
    /// about the chord (positive swings the low point to the right).
    pub fn centre_at(&self, x_m: f64, swing_rad: f64) -> Vector3<f64> {
        let cat = &self.catenary;
        let chord = self.a_enu + self.u * x_m + Vector3::z() * cat.chord_z_m(x_m);
        let drop = cat.chord_z_m(x_m) - cat.z_m(x_m);
        if swing_rad == 0.0 {
            return chord - Vector3::z() * drop;
        }
        let axis = Unit::new_normalize(self.b_enu - self.a_enu);
        let down = Rotation3::from_axis_angle(&axis, -swing_rad) * (-Vector3::z() * drop);
        chord + down
    }

    /// Unit tangent of the still-air curve at `x_m`.
    pub fn tangent_at(&self, x_m: f64) -> Vector3<f64> {
        (self.u + Vector3::z() * self.catenary.slope(x_m)).normalize()
    }
}

/// One phase over one span.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseSpan {
    /// Phase name.
    pub name: String,
    /// The bundle (centre curve and sub-conductor offsets).
    pub wire: WireSpan,
    /// Sag figures of the centre curve.
    pub sag: SagTruth,
    /// Spacers in order from tower A.
    pub spacers: Vec<Spacer>,
    /// Number of sub-conductors.
    pub subconductors: u32,
    /// Sub-conductor spacing, metres.
    pub bundle_spacing_m: f64,
}

/// A span between two consecutive towers.
#[derive(Debug, Clone, PartialEq)]
pub struct Span {
    /// Index from 1.
    pub index: usize,
    /// Tower index (into [`World::towers`]) of A.
    pub from: usize,
    /// Tower index of B.
    pub to: usize,
    /// Phases, left to right looking from A to B.
    pub phases: Vec<PhaseSpan>,
    /// Ground wires.
    pub ground_wires: Vec<WireSpan>,
}

/// The whole simulated world.
#[derive(Debug, Clone)]
pub struct World {
    /// The local ENU frame about the scenario origin.
    pub frame: LocalFrame,
    /// The terrain.
    pub terrain: Terrain,
    /// Towers in line order.
    pub towers: Vec<Tower>,
    /// Spans in line order.
    pub spans: Vec<Span>,
    /// Wind.
    pub wind: WindSpec,
}

/// Horizontal stations (metres from A) of `n` spacers: subspans along the conductor with the two end subspans
/// about 60 % of the interior ones, interior subspans staggered by up to ±10 % (seeded).
pub fn spacer_stations(cat: &Catenary, n: usize, rng: &mut impl Rng) -> Vec<f64> {
    if n == 0 {
        return Vec::new();
    }
    let total = cat.arc_length_m(cat.span_m);
    let end_ratio = 0.6;
    let mut sub: Vec<f64> = (0..n.saturating_sub(1))
        .map(|_| rng.random_range(0.9..1.1))
        .collect();
    let interior: f64 = sub.iter().sum();
    let unit = total / (interior + 2.0 * end_ratio);
    for s in &mut sub {
        *s *= unit;
    }
    let mut arc = end_ratio * unit;
    let mut out = vec![cat.x_at_arc_length(arc)];
    for s in sub {
        arc += s;
        out.push(cat.x_at_arc_length(arc));
    }
    out
}

fn horizontal(v: Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.x, v.y, 0.0).normalize()
}

fn right_of(u: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(u.y, -u.x, 0.0)
}

impl World {
    /// Builds the world of a (validated) scenario.
    pub fn build(s: &Scenario) -> Result<Self, WorldError> {
        s.validate()?;
        let origin = Geodetic {
            lat_deg: s.origin.lat_deg,
            lon_deg: s.origin.lon_deg,
            h_m: s.origin.h_m,
        };
        let frame = LocalFrame::new(origin);
        let line = &s.line;
        // Tower horizontal positions and directions.
        let mut az = s.line.azimuth_deg.to_radians();
        let mut pos = Vector2::zeros();
        let mut axis = Vec::new();
        let mut dirs_in = Vec::new();
        let mut dirs_out = Vec::new();
        for (i, t) in line.towers.iter().enumerate() {
            let dir = Vector2::new(az.sin(), az.cos());
            if i > 0 {
                pos += dir * t.span_m;
                dirs_in.push(dir);
                az += t.turn_deg.to_radians();
            } else {
                dirs_in.push(dir);
            }
            dirs_out.push(Vector2::new(az.sin(), az.cos()));
            let profile = t.ground_h_m.unwrap_or(s.terrain.base_h_m) - s.origin.h_m;
            axis.push((pos, profile));
        }
        let terrain = Terrain::new(
            axis.clone(),
            s.terrain.relief_m,
            s.terrain.relief_wavelength_m,
            s.seed,
        );
        let mut phases_sorted: Vec<_> = line.phases.iter().collect();
        phases_sorted.sort_by(|a, b| a.lateral_m.total_cmp(&b.lateral_m));
        let gw_extra = line
            .ground_wires
            .iter()
            .map(|g| g.height_above_attach_m)
            .fold(0.0, f64::max);
        let max_offset = line
            .phases
            .iter()
            .map(|p| p.height_offset_m)
            .fold(0.0, f64::max);
        let towers: Vec<Tower> = line
            .towers
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let (p, _) = axis[i];
                let along2 = (dirs_in[i] + dirs_out[i]).normalize();
                let along = Vector3::new(along2.x, along2.y, 0.0);
                // Keep the cross-arm perpendicular to the bisector; stretch so that lateral offsets stay
                // perpendicular distances on both spans.
                let half_turn = 0.5 * dirs_in[i].angle(&dirs_out[i]);
                let crossarm_right = right_of(&along) / half_turn.cos();
                Tower {
                    id: t.id.clone(),
                    base_enu: terrain.ground_point(p.x, p.y),
                    crossarm_right,
                    along,
                    attach_heights_m: phases_sorted
                        .iter()
                        .map(|ph| (ph.name.clone(), t.attach_h_m + ph.height_offset_m))
                        .collect(),
                    top_h_m: t.attach_h_m + max_offset + gw_extra.max(3.0),
                }
            })
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(s.seed ^ 0x5ace_5ace);
        let mut next_id: u16 = 1;
        let mut spans = Vec::new();
        for (j, sp) in line.spans.iter().enumerate() {
            let (ta, tb) = (&towers[j], &towers[j + 1]);
            let mut phases = Vec::new();
            let mut first_sag = None;
            for ph in &phases_sorted {
                let a = ta.base_enu
                    + ta.crossarm_right * ph.lateral_m
                    + Vector3::z() * (line.towers[j].attach_h_m + ph.height_offset_m);
                let b = tb.base_enu
                    + tb.crossarm_right * ph.lateral_m
                    + Vector3::z() * (line.towers[j + 1].attach_h_m + ph.height_offset_m);
                let u = horizontal(b - a);
                let span_h = Vector3::new(b.x - a.x, b.y - a.y, 0.0).norm();
                let dh = b.z - a.z;
                let cat = match (sp.sag_m, sp.horizontal_tension_n) {
                    (Some(sag), _) => Catenary::from_sag(span_h, dh, sag),
                    (None, Some(h)) => {
                        Catenary::from_tension(span_h, dh, h, line.conductor.weight_n_per_m)
                    }
                    (None, None) => Err(CatenaryError::SagUnreachable {
                        span_m: span_h,
                        sag_m: f64::NAN,
                    }),
                }
                .map_err(|source| WorldError::Catenary {
                    span: j + 1,
                    phase: ph.name.clone(),
                    source,
                })?;
                let v = right_of(&u);
                let offsets: Vec<Vector3<f64>> =
                    bundle_offsets(ph.subconductors, ph.bundle_spacing_m)
                        .iter()
                        .map(|o| v * o.x + Vector3::z() * o.y)
                        .collect();
                let wire = WireSpan {
                    a_enu: a,
                    b_enu: b,
                    u,
                    v,
                    catenary: cat,
                    offsets: offsets.clone(),
                    diameter_m: line.conductor.diameter_m,
                };
                let n_spacers = if ph.subconductors >= 2 {
                    sp.spacers as usize
                } else {
                    0
                };
                let spacers = spacer_stations(&cat, n_spacers, &mut rng)
                    .into_iter()
                    .enumerate()
                    .map(|(k, x)| {
                        let id = next_id;
                        next_id = next_id.saturating_add(1);
                        Spacer {
                            instance_id: id,
                            span: j + 1,
                            phase: ph.name.clone(),
                            index: k,
                            x_m: x,
                            centre_enu: wire.centre_at(x, 0.0),
                            tangent: wire.tangent_at(x),
                            clamp_offsets: offsets.clone(),
                        }
                    })
                    .collect();
                let sag = cat.sag();
                first_sag.get_or_insert(sag.sag_m);
                phases.push(PhaseSpan {
                    name: ph.name.clone(),
                    wire,
                    sag,
                    spacers,
                    subconductors: ph.subconductors,
                    bundle_spacing_m: ph.bundle_spacing_m,
                });
            }
            let mut ground_wires = Vec::new();
            for g in &line.ground_wires {
                let top_a = line.towers[j].attach_h_m + max_offset + g.height_above_attach_m;
                let top_b = line.towers[j + 1].attach_h_m + max_offset + g.height_above_attach_m;
                let a = ta.base_enu + ta.crossarm_right * g.lateral_m + Vector3::z() * top_a;
                let b = tb.base_enu + tb.crossarm_right * g.lateral_m + Vector3::z() * top_b;
                let span_h = Vector3::new(b.x - a.x, b.y - a.y, 0.0).norm();
                let sag = first_sag.unwrap_or(span_h / 40.0) * g.sag_ratio;
                let cat = Catenary::from_sag(span_h, b.z - a.z, sag).map_err(|source| {
                    WorldError::Catenary {
                        span: j + 1,
                        phase: "ground wire".into(),
                        source,
                    }
                })?;
                let u = horizontal(b - a);
                ground_wires.push(WireSpan {
                    a_enu: a,
                    b_enu: b,
                    u,
                    v: right_of(&u),
                    catenary: cat,
                    offsets: vec![Vector3::zeros()],
                    diameter_m: g.diameter_m,
                });
            }
            spans.push(Span {
                index: j + 1,
                from: j,
                to: j + 1,
                phases,
                ground_wires,
            });
        }
        Ok(Self {
            frame,
            terrain,
            towers,
            spans,
            wind: s.wind,
        })
    }

    /// Every spacer of the world.
    pub fn spacers(&self) -> impl Iterator<Item = &Spacer> {
        self.spans
            .iter()
            .flat_map(|s| s.phases.iter().flat_map(|p| p.spacers.iter()))
    }

    /// Swing angle of the conductor planes at time `t_s` (seconds since survey start), radians.
    pub fn swing_rad(&self, t_s: f64) -> f64 {
        let w = &self.wind;
        (w.mean_swing_deg
            + w.swing_amplitude_deg * (std::f64::consts::TAU * t_s / w.swing_period_s).sin())
        .to_radians()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn smoke() -> Scenario {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper.toml");
        Scenario::load(&p).unwrap()
    }

    #[test]
    fn paper_world_matches_the_reference_experiment() {
        let w = World::build(&smoke()).unwrap();
        assert_eq!(w.spans.len(), 10);
        let n: usize = w.spacers().count();
        assert!((60..=90).contains(&n), "{n} spacers");
        for s in &w.spans {
            let p = &s.phases[0];
            assert!((360.0..=416.0).contains(&p.wire.catenary.span_m));
            assert!((6.9..=17.1).contains(&p.sag.sag_m), "{}", p.sag.sag_m);
            assert!((6..=9).contains(&p.spacers.len()));
            // Spacers lie on the curve, ordered, with shorter end subspans.
            let xs: Vec<f64> = p.spacers.iter().map(|s| s.x_m).collect();
            assert!(xs.windows(2).all(|w| w[1] > w[0]));
            let first = xs[0];
            let interior = (xs[xs.len() - 1] - xs[0]) / (xs.len() - 1) as f64;
            assert!(first < interior * 0.8, "end subspan {first} vs {interior}");
            for sp in &p.spacers {
                let c = p.wire.centre_at(sp.x_m, 0.0);
                assert!((c - sp.centre_enu).norm() < 1e-9);
            }
            // Attachments sit at the towers' attachment heights.
            let ta = &w.towers[s.from];
            assert!((p.wire.a_enu.z - ta.base_enu.z - ta.attach_heights_m[0].1).abs() < 1e-9);
        }
    }

    #[test]
    fn swing_keeps_attachments_and_moves_the_low_point_sideways() {
        let w = World::build(&smoke()).unwrap();
        let p = &w.spans[0].phases[0].wire;
        let l = p.catenary.span_m;
        for x in [0.0, l] {
            assert!((p.centre_at(x, 0.3) - p.centre_at(x, 0.0)).norm() < 1e-9);
        }
        let still = p.centre_at(l / 2.0, 0.0);
        let swung = p.centre_at(l / 2.0, 0.3);
        assert!((swung - still).dot(&p.v) > 0.5);
        assert!(swung.z > still.z);
    }
}
