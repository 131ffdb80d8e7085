//! Sub-pixel spacer centres from the image's point symmetry.
//!
//! A spacer and the sub-conductors it clamps are point-symmetric about the spacer's centre (a twin bar,
//! a quad frame seen obliquely as a parallelogram, a hexagon), and that centre is the point the ground
//! triangulates. The segmenter's mask is not: at stride 2 it misses the thin ends of near spacers and
//! half of far ones, so its centroid is off by 1.4 px (median, held-out tiles). [`refine`] moves the
//! mask centroid to the centre `c` that minimises the symmetry cost
//!
//! `E(c) = Σ_d Σ_rgb (I(c + d) − I(c − d))²` over the offsets `d` of a disc of radius `R`
//! (the mask's extent plus a margin),
//!
//! first on the integer pixels within `search_px` of the centroid (pixel-exact pairs, the disc's offsets
//! thinned to a lattice of step `R / coarse_span` so that the search costs about the same for every
//! size), then by bilinear interpolation on a quarter-pixel grid around the best one with every offset,
//! and a parabola through the last three costs per axis. A minimum on the edge of the search square is not a minimum: the centroid is kept.
//! So is it when the disc does not fit in the frame, and when the minimum lies further from the centroid
//! than the spacer's size allows (`max_move_share` of the extent, at least `max_move_min_px`): a small
//! spacer's search square reaches past it onto its conductors, which are symmetric about every point
//! of their midline (held-out tiles, session 14: 4 of 153 spacers were lost that way, none gained).
//! Background clutter is not symmetric about the spacer and adds to `E` everywhere; it does not move
//! the minimum as long as the spacer dominates the disc.

use nalgebra::Vector2;

use crate::frame::RgbFrame;

/// Settings of the symmetry refinement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SymmetryConfig {
    /// Refine at all; off = the mask centroid as it is.
    pub enabled: bool,
    /// Half side of the integer search square around the mask centroid, pixels.
    pub search_px: u32,
    /// Disc radius = `radius_gain` × the mask's larger bounding-box side + `radius_margin_px` …
    pub radius_gain: f64,
    /// … (see `radius_gain`), pixels.
    pub radius_margin_px: f64,
    /// … clamped to at most this, pixels.
    pub max_radius_px: u32,
    /// The integer search uses every `max(1, R / coarse_span)`-th offset in x and y.
    pub coarse_span: u32,
    /// No refinement when less than this radius fits in the frame, pixels.
    pub min_radius_px: u32,
    /// The centroid is kept when the refined centre is further from it than this share of the extent …
    pub max_move_share: f64,
    /// … or than this, whichever is larger, pixels.
    pub max_move_min_px: f64,
}

impl Default for SymmetryConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            search_px: 8,
            radius_gain: 1.0,
            radius_margin_px: 3.0,
            max_radius_px: 32,
            coarse_span: 12,
            min_radius_px: 4,
            max_move_share: 0.3,
            max_move_min_px: 4.0,
        }
    }
}

/// Step of the interpolated grid, pixels.
const FINE_STEP_PX: f64 = 0.25;
/// Moves of the interpolated 3×3 search before it stops.
const FINE_MOVES: usize = 4;

/// The centre of point symmetry near `start` (pixels, origin at the centre of the top-left pixel) of a
/// spacer whose mask's larger bounding-box side is `extent_px`; `None` where there is no clear one (see
/// the module doc) or the input is not finite.
pub fn refine(
    frame: &RgbFrame,
    start: &Vector2<f64>,
    extent_px: f64,
    cfg: &SymmetryConfig,
) -> Option<Vector2<f64>> {
    let finite = start.iter().all(|v| v.is_finite()) && extent_px.is_finite();
    if !cfg.enabled || !frame.is_consistent() || !finite {
        return None;
    }
    let (w, h) = (i64::from(frame.width_px), i64::from(frame.height_px));
    let (cx0, cy0) = (start.x.round(), start.y.round());
    if cx0 < 0.0 || cy0 < 0.0 || cx0 >= w as f64 || cy0 >= h as f64 {
        return None;
    }
    let (cx0, cy0) = (cx0 as i64, cy0 as i64);
    let search = i64::from(cfg.search_px);
    // Room for the disc at every candidate, and for the interpolated steps (< 1 px beyond the best).
    let room = cx0.min(cy0).min(w - 1 - cx0).min(h - 1 - cy0) - search - 2;
    let wanted = (cfg.radius_gain * extent_px + cfg.radius_margin_px)
        .round()
        .clamp(0.0, f64::from(cfg.max_radius_px)) as i64;
    let radius = wanted.min(room);
    if radius < i64::from(cfg.min_radius_px.max(1)) {
        return None;
    }
    let img = Image::new(frame);
    let step = (radius / i64::from(cfg.coarse_span.max(1))).max(1);
    let coarse = img.pairs(&half_disc(radius, step));
    let fine = img.pairs(&half_disc(radius, 1));

    // Integer pixels: pairs are exact.
    let mut best: Option<(u64, i64, i64)> = None;
    for dy in -search..=search {
        for dx in -search..=search {
            let c = img.cost_int(img.at(cx0 + dx, cy0 + dy), &coarse);
            if best.is_none_or(|(b, _, _)| c < b) {
                best = Some((c, dx, dy));
            }
        }
    }
    let (_, dx, dy) = best?;
    if dx.abs() == search || dy.abs() == search {
        return None;
    }

    // Quarter pixels, interpolated.
    let (mut x, mut y) = ((cx0 + dx) as f64, (cy0 + dy) as f64);
    // The 3×3 costs around (x, y); after a move by (di, dj) cells the costs the old grid already holds are
    // taken over (quarter-pixel coordinates are exact, so they are the same numbers).
    let grid = |x: f64, y: f64, old: Option<(&[[f64; 3]; 3], usize, usize)>| -> [[f64; 3]; 3] {
        let mut g = [[0.0; 3]; 3];
        for (j, row) in g.iter_mut().enumerate() {
            for (i, v) in row.iter_mut().enumerate() {
                let reuse = old.and_then(|(o, di, dj)| {
                    let (oi, oj) = ((i + di).checked_sub(1)?, (j + dj).checked_sub(1)?);
                    o.get(oj)?.get(oi).copied()
                });
                *v = reuse.unwrap_or_else(|| {
                    img.cost_bilinear(
                        x + (i as f64 - 1.0) * FINE_STEP_PX,
                        y + (j as f64 - 1.0) * FINE_STEP_PX,
                        &fine,
                    )
                });
            }
        }
        g
    };
    let mut g = grid(x, y, None);
    for _ in 0..FINE_MOVES {
        let (mut bi, mut bj) = (1, 1);
        for (j, row) in g.iter().enumerate() {
            for (i, v) in row.iter().enumerate() {
                if *v < g[bj][bi] {
                    (bi, bj) = (i, j);
                }
            }
        }
        if (bi, bj) == (1, 1) {
            break;
        }
        x += (bi as f64 - 1.0) * FINE_STEP_PX;
        y += (bj as f64 - 1.0) * FINE_STEP_PX;
        g = grid(x, y, Some((&g, bi, bj)));
    }
    let ox = parabola_vertex(g[1][0], g[1][1], g[1][2]);
    let oy = parabola_vertex(g[0][1], g[1][1], g[2][1]);
    let out = Vector2::new(x + ox * FINE_STEP_PX, y + oy * FINE_STEP_PX);
    let max_move = (cfg.max_move_share * extent_px).max(cfg.max_move_min_px);
    (out.iter().all(|v| v.is_finite()) && (out - start).norm() <= max_move).then_some(out)
}

/// The vertex of the parabola through (−1, a), (0, b), (1, c), clamped to ±½; 0 where it is not convex.
fn parabola_vertex(a: f64, b: f64, c: f64) -> f64 {
    let den = a - 2.0 * b + c;
    if den.is_finite() && den > 0.0 {
        (0.5 * (a - c) / den).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

/// One offset of each ± pair within radius `r` (the pair (d, −d) counts once), on the lattice of `step`.
fn half_disc(r: i64, step: i64) -> Vec<(i64, i64)> {
    let mut out = Vec::new();
    for dy in (0..=r).filter(|v| v % step == 0) {
        for dx in (-r..=r).filter(|v| v % step == 0) {
            if (dy > 0 || dx > 0) && dx * dx + dy * dy <= r * r {
                out.push((dx, dy));
            }
        }
    }
    out
}

/// A view of the frame's bytes with the cost functions. Callers keep every sample inside the frame
/// (`refine`'s `room`).
struct Image<'a> {
    data: &'a [u8],
    width: i64,
}

impl<'a> Image<'a> {
    fn new(frame: &'a RgbFrame) -> Self {
        Self {
            data: &frame.data,
            width: i64::from(frame.width_px),
        }
    }

    /// Byte index of pixel (x, y).
    fn at(&self, x: i64, y: i64) -> usize {
        3 * (y * self.width + x) as usize
    }

    /// Byte distance of each offset.
    fn pairs(&self, offsets: &[(i64, i64)]) -> Vec<usize> {
        offsets
            .iter()
            .map(|&(dx, dy)| 3 * (dy * self.width + dx).unsigned_abs() as usize)
            .collect()
    }

    /// `E` at the integer centre with byte index `c` (`pairs`: byte distances; each pair is `c ± d`).
    fn cost_int(&self, c: usize, pairs: &[usize]) -> u64 {
        let d = self.data;
        let mut sum = 0u64;
        for &o in pairs {
            let (a, b) = (&d[c + o..c + o + 3], &d[c - o..c - o + 3]);
            for k in 0..3 {
                let v = i32::from(a[k]) - i32::from(b[k]);
                sum += (v * v) as u64;
            }
        }
        sum
    }

    /// `E` at a fractional centre: both samples of a pair share the centre's fractional part, so one
    /// set of bilinear weights serves every pair.
    fn cost_bilinear(&self, cx: f64, cy: f64, pairs: &[usize]) -> f64 {
        let (x0, y0) = (cx.floor(), cy.floor());
        let (fx, fy) = (cx - x0, cy - y0);
        let (x0, y0) = (x0 as i64, y0 as i64);
        let wts = [
            (1.0 - fx) * (1.0 - fy),
            fx * (1.0 - fy),
            (1.0 - fx) * fy,
            fx * fy,
        ];
        let row = 3 * self.width as usize;
        let sample = |i: usize, k: usize| -> f64 {
            let d = self.data;
            wts[0] * f64::from(d[i + k])
                + wts[1] * f64::from(d[i + 3 + k])
                + wts[2] * f64::from(d[i + row + k])
                + wts[3] * f64::from(d[i + row + 3 + k])
        };
        let c = self.at(x0, y0);
        let mut sum = 0.0;
        for &o in pairs {
            // c + d and c − d, each the top-left of its 2×2 neighbourhood.
            let (a, b) = (c + o, c - o);
            for k in 0..3 {
                let d = sample(a, k) - sample(b, k);
                sum += d * d;
            }
        }
        sum
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tilted bar with two conductors (`segment::synth::spacer_scene`).
    fn scene(cx: f64, cy: f64) -> RgbFrame {
        crate::segment::synth::spacer_scene(
            96,
            80,
            (cx, cy),
            0.3f64.atan2(0.9),
            (2.0, 9.0),
            6.0,
            30.0,
        )
    }

    #[test]
    fn finds_the_centre_of_a_symmetric_spacer_from_a_biased_start() {
        let cfg = SymmetryConfig::default();
        for (cx, cy) in [(47.3, 39.6), (46.0, 40.0), (48.75, 38.2)] {
            let f = scene(cx, cy);
            for start in [
                (cx + 3.2, cy - 2.1),
                (cx - 4.6, cy + 1.4),
                (cx + 0.4, cy + 0.3),
            ] {
                let r = refine(&f, &Vector2::new(start.0, start.1), 18.0, &cfg).unwrap();
                let e = ((r.x - cx).powi(2) + (r.y - cy).powi(2)).sqrt();
                assert!(
                    e < 0.15,
                    "centre ({cx}, {cy}) from {start:?}: {r:?}, error {e:.3} px"
                );
            }
        }
    }

    #[test]
    fn keeps_the_centroid_where_there_is_no_clear_centre() {
        let cfg = SymmetryConfig::default();
        let f = scene(47.3, 39.6);
        // The spacer is beyond the search square (across the conductors: along them, two parallel
        // lines are symmetric about every point of their midline): the minimum lands on its edge.
        assert!(refine(&f, &Vector2::new(47.3 - 4.0, 39.6 + 13.0), 18.0, &cfg).is_none());
        // A start 6.4 px off: further than extent 18 lets the centre move (0.3 × 18 = 5.4 px), so the
        // centroid is kept; a looser share takes the centre found.
        let start = Vector2::new(47.3 - 6.0, 39.6 + 2.2);
        assert!(refine(&f, &start, 18.0, &cfg).is_none());
        let loose = SymmetryConfig {
            max_move_share: 0.4,
            ..cfg
        };
        let r = refine(&f, &start, 18.0, &loose).unwrap();
        assert!((r - Vector2::new(47.3, 39.6)).norm() < 0.15, "{r:?}");
        // Too near the border for any disc.
        assert!(refine(&f, &Vector2::new(5.0, 5.0), 18.0, &cfg).is_none());
        // Outside the frame, non-finite, or switched off.
        assert!(refine(&f, &Vector2::new(-3.0, 40.0), 18.0, &cfg).is_none());
        assert!(refine(&f, &Vector2::new(f64::NAN, 40.0), 18.0, &cfg).is_none());
        assert!(refine(&f, &Vector2::new(47.0, 40.0), f64::INFINITY, &cfg).is_none());
        let off = SymmetryConfig {
            enabled: false,
            ..cfg
        };
        assert!(refine(&f, &Vector2::new(47.0, 40.0), 18.0, &off).is_none());
        // A flat frame has no minimum off the start: every candidate ties and the first one (an edge
        // of the square) wins.
        let flat = RgbFrame::filled(96, 80, [100, 100, 100]);
        assert!(refine(&flat, &Vector2::new(47.0, 40.0), 18.0, &cfg).is_none());
    }
}
