//! The conductor-curve gate: of the triangulated spacer candidates of a span, keep those that lie on a smooth
//! conductor curve, at most one curve per phase of the ledger, and merge candidates that are one spacer.
//!
//! A phase's conductor hangs in a near-vertical plane as a shallow curve (catenary; a parabola in the chord
//! frame to within centimetres for sags under 8 % of the span). False detections that survive the epipolar
//! vote (typically ghost intersections of detections along a conductor, which the along-line flight cannot
//! separate epipolarly) land off that curve. Per span:
//!
//! 1. Curve hypotheses. With attachment heights in the ledger: for every phase and every candidate, the
//!    parabola through the phase's two attachment points and the candidate (one parameter, the sag). Without
//!    them: the parabola through every triple of candidates (a seeded sample when there are many) that lie
//!    within one phase's lateral width, spread along the span, and sag downwards by at most the allowed
//!    fraction of the span.
//! 2. Consensus: a hypothesis scores the weight (views) of the candidates within `tolerance_m` vertically and
//!    `phase_half_width_m` laterally of it; the best is refitted to its inliers (least squares, attachments
//!    held) and its inliers recounted.
//! 3. The inliers form a phase and leave the pool; repeat while the ledger has phases left (or, without
//!    phase names, while a curve gathers `min_support` candidates), so the ledger's phase count bounds the
//!    phases.
//! 4. Along one phase, candidates closer than `min_separation_m` are one spacer: the lighter merges into the
//!    heavier.

use nalgebra::{Matrix3, Vector3};

use crate::ledger::LedgerEnu;

/// A triangulated spacer candidate placed on its span.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Span index, from 1.
    pub span: usize,
    /// Horizontal distance along the span from its first tower, metres.
    pub along_m: f64,
    /// Signed horizontal offset from the tower line, positive to the right, metres.
    pub across_m: f64,
    /// Height (ENU up), metres.
    pub up_m: f64,
    /// Evidence, e.g. the number of views (> 0).
    pub weight: f64,
}

/// Settings of [`curve_gate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurveGateConfig {
    /// Largest vertical distance of an inlier from the phase curve, metres (covers triangulation with biased
    /// pose priors, wind swing and the parabola–catenary difference).
    pub tolerance_m: f64,
    /// Largest lateral distance of an inlier from its phase's median offset, metres.
    pub phase_half_width_m: f64,
    /// Largest sag as a fraction of the span length.
    pub max_sag_fraction: f64,
    /// Candidates of one phase closer than this along the span are one spacer, metres.
    pub min_separation_m: f64,
    /// Without phase names in the ledger, a curve needs this many candidates to become a phase.
    pub min_support: usize,
    /// Without phase names, at most this many phases per span.
    pub max_phases: usize,
    /// Triples sampled per span when there are too many to try them all.
    pub max_triples: usize,
    /// Seed of that sampling.
    pub seed: u64,
}

impl Default for CurveGateConfig {
    fn default() -> Self {
        Self {
            tolerance_m: 1.0,
            phase_half_width_m: 2.0,
            max_sag_fraction: 0.08,
            min_separation_m: 4.0,
            min_support: 3,
            max_phases: 3,
            max_triples: 4000,
            seed: 0x5ea_c0de,
        }
    }
}

/// What the gate decided for one candidate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// On the curve of phase `phase` (0-based, left to right within the span).
    Keep {
        /// Phase index.
        phase: usize,
    },
    /// The same spacer as candidate `into` (which is kept).
    MergeInto {
        /// Index of the kept candidate.
        into: usize,
    },
    /// Not on any phase's curve (or beyond the ledger's phase count).
    OffCurve,
}

/// A phase curve `up(u) = c0 + c1 u + c2 u²`, `u = along / span length`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Curve {
    c: Vector3<f64>,
    /// Attachment heights it was anchored to, if any.
    anchors: Option<(f64, f64)>,
}

impl Curve {
    fn eval(&self, u: f64) -> f64 {
        self.c.x + self.c.y * u + self.c.z * u * u
    }

    /// Through both anchors with mid-span sag `sag_m` below the chord.
    fn anchored(za: f64, zb: f64, sag_m: f64) -> Self {
        Self {
            c: Vector3::new(za, zb - za - 4.0 * sag_m, 4.0 * sag_m),
            anchors: Some((za, zb)),
        }
    }

    /// Mid-span sag below the chord of the curve's own end heights, metres.
    fn sag_m(&self) -> f64 {
        self.c.z / 4.0
    }
}

struct Pool<'a> {
    cands: &'a [Candidate],
    idx: Vec<usize>,
    length_m: f64,
}

impl Pool<'_> {
    fn u(&self, i: usize) -> f64 {
        self.cands[i].along_m / self.length_m
    }

    /// Inliers of `curve` about lateral centre `across_m`.
    fn inliers(&self, curve: &Curve, across_m: f64, cfg: &CurveGateConfig) -> Vec<usize> {
        self.idx
            .iter()
            .copied()
            .filter(|&i| {
                let c = &self.cands[i];
                (c.up_m - curve.eval(self.u(i))).abs() <= cfg.tolerance_m
                    && (c.across_m - across_m).abs() <= cfg.phase_half_width_m
            })
            .collect()
    }

    fn weight(&self, set: &[usize]) -> f64 {
        set.iter().map(|&i| self.cands[i].weight).sum()
    }

    fn median_across(&self, set: &[usize]) -> f64 {
        let mut v: Vec<f64> = set.iter().map(|&i| self.cands[i].across_m).collect();
        v.sort_by(f64::total_cmp);
        match v.len() {
            0 => 0.0,
            n if n % 2 == 1 => v[n / 2],
            n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
        }
    }

    /// Least-squares refit of `curve`'s family to `set`.
    fn refit(&self, curve: &Curve, set: &[usize]) -> Option<Curve> {
        match curve.anchors {
            Some((za, zb)) => {
                let (mut num, mut den) = (0.0, 0.0);
                for &i in set {
                    let u = self.u(i);
                    let g = 4.0 * u * (1.0 - u);
                    let chord = za + (zb - za) * u;
                    num += self.cands[i].weight * g * (chord - self.cands[i].up_m);
                    den += self.cands[i].weight * g * g;
                }
                (den > 1e-9).then(|| Curve::anchored(za, zb, num / den))
            }
            None => {
                if set.len() < 3 {
                    return Some(*curve);
                }
                let mut a = Matrix3::zeros();
                let mut b = Vector3::zeros();
                for &i in set {
                    let u = self.u(i);
                    let row = Vector3::new(1.0, u, u * u);
                    let w = self.cands[i].weight;
                    a += row * row.transpose() * w;
                    b += row * (w * self.cands[i].up_m);
                }
                let c = a.try_inverse()? * b;
                c.iter()
                    .all(|v| v.is_finite())
                    .then_some(Curve { c, anchors: None })
            }
        }
    }
}

struct SplitMix(u64);

impl SplitMix {
    fn below(&mut self, n: usize) -> usize {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) % n.max(1) as u64) as usize
    }
}

/// The best-supported curve of the pool: `(curve, lateral centre, inliers)`.
fn best_curve(
    pool: &Pool<'_>,
    anchors: &[(f64, f64)],
    cfg: &CurveGateConfig,
    rng: &mut SplitMix,
) -> Option<(Curve, f64, Vec<usize>)> {
    let max_sag_m = cfg.max_sag_fraction * pool.length_m;
    let mut hypotheses: Vec<(Curve, f64)> = Vec::new();
    if anchors.is_empty() {
        let n = pool.idx.len();
        let all = n * n.saturating_sub(1) * n.saturating_sub(2) / 6;
        let mut triples = Vec::new();
        if all <= cfg.max_triples {
            for a in 0..n {
                for b in a + 1..n {
                    for c in b + 1..n {
                        triples.push([a, b, c]);
                    }
                }
            }
        } else {
            for _ in 0..cfg.max_triples {
                let t = [rng.below(n), rng.below(n), rng.below(n)];
                if t[0] != t[1] && t[1] != t[2] && t[0] != t[2] {
                    triples.push(t);
                }
            }
        }
        for t in triples {
            let ids = t.map(|k| pool.idx[k]);
            let us = ids.map(|i| pool.u(i));
            let acr = ids.map(|i| pool.cands[i].across_m);
            let lo = acr.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = acr.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let umin = us.iter().copied().fold(f64::INFINITY, f64::min);
            let umax = us.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            if hi - lo > 2.0 * cfg.phase_half_width_m || umax - umin < 0.2 {
                continue;
            }
            let mut a = Matrix3::zeros();
            let mut b = Vector3::zeros();
            for (k, &i) in ids.iter().enumerate() {
                a.set_row(k, &Vector3::new(1.0, us[k], us[k] * us[k]).transpose());
                b[k] = pool.cands[i].up_m;
            }
            let Some(inv) = a.try_inverse() else { continue };
            let curve = Curve {
                c: inv * b,
                anchors: None,
            };
            let sag = curve.sag_m();
            if sag.is_finite() && sag >= -cfg.tolerance_m && sag <= max_sag_m {
                hypotheses.push((curve, (lo + hi) * 0.5));
            }
        }
    } else {
        for &(za, zb) in anchors {
            for &i in &pool.idx {
                let u = pool.u(i);
                if !(0.02..=0.98).contains(&u) {
                    continue;
                }
                let chord = za + (zb - za) * u;
                let sag = (chord - pool.cands[i].up_m) / (4.0 * u * (1.0 - u));
                if sag >= -cfg.tolerance_m && sag <= max_sag_m {
                    hypotheses.push((Curve::anchored(za, zb, sag), pool.cands[i].across_m));
                }
            }
        }
    }
    let mut best: Option<(f64, Curve, f64, Vec<usize>)> = None;
    for (curve, across) in hypotheses {
        let set = pool.inliers(&curve, across, cfg);
        let score = pool.weight(&set);
        if best.as_ref().is_none_or(|b| score > b.0) {
            best = Some((score, curve, across, set));
        }
    }
    let (_, mut curve, mut across, mut set) = best?;
    // Refine twice: refit, re-centre laterally, recount.
    for _ in 0..2 {
        let Some(c) = pool.refit(&curve, &set) else {
            break;
        };
        let centre = pool.median_across(&set);
        let again = pool.inliers(&c, centre, cfg);
        if pool.weight(&again) + 1e-9 < pool.weight(&set) {
            break;
        }
        (curve, across, set) = (c, centre, again);
    }
    Some((curve, across, set))
}

/// Decide, for every candidate, whether it lies on a phase curve of its span (see the module docs).
/// Candidates of spans the ledger does not have are [`Verdict::OffCurve`].
pub fn curve_gate(cands: &[Candidate], ledger: &LedgerEnu, cfg: &CurveGateConfig) -> Vec<Verdict> {
    let mut verdict = vec![Verdict::OffCurve; cands.len()];
    let mut rng = SplitMix(cfg.seed);
    for span in 1..=ledger.n_spans() {
        let Some((_, length_m)) = ledger.span_axis(span) else {
            continue;
        };
        let mut pool = Pool {
            cands,
            idx: (0..cands.len())
                .filter(|&i| {
                    let c = &cands[i];
                    c.span == span
                        && c.weight > 0.0
                        && [c.along_m, c.across_m, c.up_m]
                            .iter()
                            .all(|v| v.is_finite())
                })
                .collect(),
            length_m,
        };
        let mut anchors = ledger.phase_attachments_z(span).unwrap_or_default();
        let named = !anchors.is_empty();
        let n_phases = if named { anchors.len() } else { cfg.max_phases };
        // (lateral centre, members) of each phase found.
        let mut phases: Vec<(f64, Vec<usize>)> = Vec::new();
        while phases.len() < n_phases && !pool.idx.is_empty() {
            let Some((_, across, set)) = best_curve(&pool, &anchors, cfg, &mut rng) else {
                break;
            };
            if set.is_empty() || (!named && set.len() < cfg.min_support) {
                break;
            }
            pool.idx.retain(|i| !set.contains(i));
            phases.push((across, set));
            // Each named phase is used once: drop the anchors nearest in height to the curve just found
            // only when the phases differ in height; with equal heights any anchor serves the next phase.
            if named && anchors.len() > 1 {
                let first = anchors[0];
                if anchors
                    .iter()
                    .all(|a| (a.0 - first.0).abs() < 1e-6 && (a.1 - first.1).abs() < 1e-6)
                {
                    anchors.pop();
                } else {
                    let mean_up = |s: &[usize]| {
                        s.iter().map(|&i| cands[i].up_m).sum::<f64>() / s.len().max(1) as f64
                    };
                    let up = mean_up(&phases.last().map(|p| p.1.clone()).unwrap_or_default());
                    let k = anchors
                        .iter()
                        .enumerate()
                        .min_by(|x, y| {
                            let dx = (0.5 * (x.1.0 + x.1.1) - up).abs();
                            let dy = (0.5 * (y.1.0 + y.1.1) - up).abs();
                            dx.total_cmp(&dy)
                        })
                        .map_or(0, |(k, _)| k);
                    anchors.remove(k);
                }
            }
        }
        phases.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (phase, (_, mut set)) in phases.into_iter().enumerate() {
            set.sort_by(|&a, &b| cands[a].along_m.total_cmp(&cands[b].along_m));
            let mut kept: Option<usize> = None;
            for i in set {
                match kept {
                    Some(k) if cands[i].along_m - cands[k].along_m < cfg.min_separation_m => {
                        if cands[i].weight > cands[k].weight {
                            verdict[k] = Verdict::MergeInto { into: i };
                            for v in verdict.iter_mut() {
                                if *v == (Verdict::MergeInto { into: k }) {
                                    *v = Verdict::MergeInto { into: i };
                                }
                            }
                            verdict[i] = Verdict::Keep { phase };
                            kept = Some(i);
                        } else {
                            verdict[i] = Verdict::MergeInto { into: k };
                        }
                    }
                    _ => {
                        verdict[i] = Verdict::Keep { phase };
                        kept = Some(i);
                    }
                }
            }
        }
    }
    verdict
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ledger::TowerEnu;

    fn ledger(heights: &[(&str, f64)]) -> LedgerEnu {
        let tower = |x: f64, z: f64| TowerEnu {
            id: format!("T{x}"),
            ground_m: Vector3::new(x, 0.0, z),
            attach_heights_m: heights.iter().map(|(n, h)| ((*n).to_owned(), *h)).collect(),
        };
        LedgerEnu {
            towers: vec![tower(0.0, 0.0), tower(300.0, 20.0)],
        }
    }

    struct Lcg(u64);
    impl Lcg {
        fn uniform(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// Spacers of phases at `offsets` (30 m attachments, 9 m sag, 300 m span rising 20 m) plus `n_false`
    /// ghosts scattered over the corridor's height window.
    fn scene(offsets: &[f64], n_false: usize, seed: u64) -> (Vec<Candidate>, Vec<Option<usize>>) {
        let mut rng = Lcg(seed);
        let mut c = Vec::new();
        let mut truth = Vec::new();
        for (p, off) in offsets.iter().enumerate() {
            for k in 1..=6 {
                let u = k as f64 / 7.0;
                let up = 30.0 + 20.0 * u - 36.0 * u * (1.0 - u) + (rng.uniform() - 0.5) * 0.3;
                c.push(Candidate {
                    span: 1,
                    along_m: 300.0 * u,
                    across_m: off + (rng.uniform() - 0.5) * 0.4,
                    up_m: up,
                    weight: 5.0,
                });
                truth.push(Some(p));
            }
        }
        for _ in 0..n_false {
            let u = 0.05 + 0.9 * rng.uniform();
            c.push(Candidate {
                span: 1,
                along_m: 300.0 * u,
                across_m: offsets[0] + (rng.uniform() - 0.5) * 3.0,
                up_m: 30.0 + 20.0 * u - 40.0 * u * (1.0 - u) * rng.uniform() * 1.6 + 1.0,
                weight: 3.0,
            });
            truth.push(None);
        }
        (c, truth)
    }

    fn score(verdict: &[Verdict], truth: &[Option<usize>]) -> (usize, usize, usize) {
        let (mut kept_true, mut kept_false, mut lost) = (0, 0, 0);
        for (v, t) in verdict.iter().zip(truth) {
            match (v, t) {
                (Verdict::Keep { .. }, Some(_)) => kept_true += 1,
                (Verdict::Keep { .. }, None) => kept_false += 1,
                (_, Some(_)) => lost += 1,
                _ => {}
            }
        }
        (kept_true, kept_false, lost)
    }

    #[test]
    fn anchored_gate_keeps_the_curve_and_drops_ghosts() {
        let led = ledger(&[("M", 30.0)]);
        for seed in 1..=5 {
            let (c, truth) = scene(&[0.0], 12, seed);
            let v = curve_gate(&c, &led, &CurveGateConfig::default());
            let (kt, kf, lost) = score(&v, &truth);
            assert_eq!((kt, lost), (6, 0), "seed {seed}: {v:?}");
            // Ghosts within the 1 m tolerance of the refitted curve may survive: they hug the conductor.
            for (i, vi) in v.iter().enumerate() {
                if truth[i].is_none() && matches!(vi, Verdict::Keep { .. }) {
                    let u = c[i].along_m / 300.0;
                    let curve = 30.0 + 20.0 * u - 36.0 * u * (1.0 - u);
                    assert!((c[i].up_m - curve).abs() <= 1.25, "seed {seed}");
                }
            }
            assert!(kf < 12, "seed {seed}: every ghost kept");
        }
    }

    #[test]
    fn unanchored_gate_finds_the_curve_by_triples() {
        let led = ledger(&[]);
        let (c, truth) = scene(&[0.0], 10, 9);
        let cfg = CurveGateConfig {
            max_phases: 1,
            ..CurveGateConfig::default()
        };
        let v = curve_gate(&c, &led, &cfg);
        let (kt, kf, lost) = score(&v, &truth);
        assert_eq!((kt, lost), (6, 0), "{v:?}");
        assert!(kf <= 3, "{kf} ghosts kept");
    }

    #[test]
    fn phase_count_is_bounded_by_the_ledger_and_phases_are_ordered() {
        // Three phases of equal height 7 m apart, ledger lists three: all kept, phases 0, 1, 2 left to right.
        let led = ledger(&[("L", 30.0), ("M", 30.0), ("R", 30.0)]);
        let (c, truth) = scene(&[-7.0, 0.0, 7.0], 0, 3);
        let v = curve_gate(&c, &led, &CurveGateConfig::default());
        for (vi, t) in v.iter().zip(&truth) {
            assert_eq!(*vi, Verdict::Keep { phase: t.unwrap() });
        }
        // The same candidates against a one-phase ledger: one phase kept, the others off the curve.
        let one = ledger(&[("M", 30.0)]);
        let v = curve_gate(&c, &one, &CurveGateConfig::default());
        assert_eq!(
            v.iter()
                .filter(|x| matches!(x, Verdict::Keep { .. }))
                .count(),
            6
        );
        assert!(
            v.iter()
                .all(|x| !matches!(x, Verdict::Keep { phase } if *phase > 0))
        );
    }

    #[test]
    fn close_candidates_merge_into_the_heavier() {
        let led = ledger(&[("M", 30.0)]);
        let (mut c, _) = scene(&[0.0], 0, 4);
        let mut twin = c[2];
        twin.along_m += 1.5;
        twin.weight = 2.0;
        c.push(twin);
        let v = curve_gate(&c, &led, &CurveGateConfig::default());
        assert_eq!(v[6], Verdict::MergeInto { into: 2 });
        assert_eq!(v[2], Verdict::Keep { phase: 0 });
    }

    #[test]
    fn other_spans_and_non_finite_candidates_are_off_curve() {
        let led = ledger(&[("M", 30.0)]);
        let mut c = scene(&[0.0], 0, 5).0;
        c[0].span = 7;
        c[1].up_m = f64::NAN;
        let v = curve_gate(&c, &led, &CurveGateConfig::default());
        assert_eq!(v[0], Verdict::OffCurve);
        assert_eq!(v[1], Verdict::OffCurve);
        assert!(matches!(v[2], Verdict::Keep { .. }));
    }
}
