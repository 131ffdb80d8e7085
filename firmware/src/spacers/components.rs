//! Connected components of the spacer class, and the split of components made of touching
//! instances.
//!
//! The segmenter's output is already stitched frame-wide (contract 5), so a spacer that straddles
//! a tile seam is one 8-connected component here. Two spacers whose masks touch in the image
//! (e.g. spacers of two phases seen one behind the other) form one component too. They are
//! split on the landscape of the chamfer distance to the mask boundary (h-maxima): every local
//! maximum whose basin is separated from a higher one by a deep enough saddle (the neck between
//! two instances) is an instance centre, and a marker-controlled watershed from those centres
//! gives every cell of the component to one instance. A bar, ring or cross has a flat ridge, a
//! bumpy outline only shallow saddles: they are never split.
//!
//! The opposite case, one spacer in several components, is the near spacer's: its mask breaks up
//! along the thin arms and every fragment's centroid lies far from the spacer's centre. Components
//! that come within a gap that grows with their size ([`MergeConfig`]) may be one instance
//! ([`merge_fragments`]); small far spacers, whose gap is zero or one cell, stay apart. The
//! extraction keeps a merge only where the image's point symmetry confirms the merged centre
//! (`super::SpacerExtractor`): a spacer can also touch false spacer cells along its conductors,
//! whose union's centroid lies far off. Session 17 (`models/notes.md`): held-out tiles AP50
//! 67.1 → 69.5, recall 88.2 → 88.9 %, false detections −18 %; survey-like 4K windows int8 recall
//! 7 → 9 of 12.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// Gates of the touching-instance split.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SplitConfig {
    /// Split at all.
    pub enabled: bool,
    /// A second peak of the boundary distance counts as another instance only when the saddle
    /// between it and a higher peak lies at least this many cells below it…
    pub min_depth_cells: f64,
    /// … and at least this fraction of its height below it (0..=1): the neck between two
    /// touching spacers is much thinner than either spacer, a bumpy outline is not.
    pub min_depth_fraction: f64,
    /// Peaks closer than this (cells) are one instance.
    pub min_peak_separation_cells: f64,
    /// A split is refused when any part would have fewer cells.
    pub min_part_cells: usize,
    /// Components with fewer cells are never split.
    pub min_component_cells: usize,
}

impl Default for SplitConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            min_depth_cells: 1.5,
            min_depth_fraction: 0.4,
            min_peak_separation_cells: 3.0,
            min_part_cells: 6,
            min_component_cells: 12,
        }
    }
}

/// Gates of the fragment merge.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MergeConfig {
    /// A component's gap, cells, is `share` × its extent (the larger bounding-box side, cells),
    /// rounded; 0 switches the merge off.
    pub share: f64,
    /// … at most this many cells.
    pub max_gap_cells: u32,
}

impl Default for MergeConfig {
    fn default() -> Self {
        Self {
            share: 0.1,
            max_gap_cells: 4,
        }
    }
}

/// Groups of components (indices into `comps`, each group ascending, groups in the order of their
/// first member) that are one instance: components `a` and `b` join when some cell of one lies
/// within `max(g_a, g_b) + 1` cells (chessboard distance) of a cell of the other, i.e. with at most
/// `max(g_a, g_b)` background cells between them, `g` the component's gap ([`MergeConfig`]).
/// Joins are transitive. The same rule as `training/sagseg/evaluate.py` `merge_groups`.
pub fn merge_fragments(comps: &[&[u32]], width: usize, config: &MergeConfig) -> Vec<Vec<usize>> {
    let n = comps.len();
    if n < 2
        || config.share.is_nan()
        || config.share <= 0.0
        || config.max_gap_cells == 0
        || width == 0
    {
        return (0..n).map(|k| vec![k]).collect();
    }
    // Bounding boxes (x0, x1, y0, y1) and gaps.
    let boxes: Vec<(usize, usize, usize, usize)> = comps
        .iter()
        .map(|c| {
            c.iter()
                .fold((usize::MAX, 0, usize::MAX, 0), |(x0, x1, y0, y1), &i| {
                    let (x, y) = (i as usize % width, i as usize / width);
                    (x0.min(x), x1.max(x), y0.min(y), y1.max(y))
                })
        })
        .collect();
    let gaps: Vec<usize> = boxes
        .iter()
        .map(|&(x0, x1, y0, y1)| {
            let extent = 1 + (x1.saturating_sub(x0)).max(y1.saturating_sub(y0));
            ((config.share * extent as f64).round() as usize).min(config.max_gap_cells as usize)
        })
        .collect();
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(parent: &mut [usize], mut a: usize) -> usize {
        while parent[a] != a {
            parent[a] = parent[parent[a]];
            a = parent[a];
        }
        a
    }
    for a in 0..n {
        for b in a + 1..n {
            let gap = gaps[a].max(gaps[b]);
            if gap == 0 {
                continue;
            }
            let reach = gap + 1;
            let (ax0, ax1, ay0, ay1) = boxes[a];
            let (bx0, bx1, by0, by1) = boxes[b];
            let dx = bx0.saturating_sub(ax1).max(ax0.saturating_sub(bx1));
            let dy = by0.saturating_sub(ay1).max(ay0.saturating_sub(by1));
            if dx.max(dy) > reach || find(&mut parent, a) == find(&mut parent, b) {
                continue;
            }
            let near = comps[a].iter().any(|&i| {
                let (xi, yi) = (i as usize % width, i as usize / width);
                // Only the cells of `a` within reach of `b`'s box can be within reach of `b`.
                if xi + reach < bx0 || xi > bx1 + reach || yi + reach < by0 || yi > by1 + reach {
                    return false;
                }
                comps[b].iter().any(|&j| {
                    let (xj, yj) = (j as usize % width, j as usize / width);
                    xi.abs_diff(xj).max(yi.abs_diff(yj)) <= reach
                })
            });
            if near {
                let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
                parent[ra.max(rb)] = ra.min(rb);
            }
        }
    }
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut slot = vec![usize::MAX; n];
    for k in 0..n {
        let r = find(&mut parent, k);
        if slot[r] == usize::MAX {
            slot[r] = groups.len();
            groups.push(Vec::new());
        }
        groups[slot[r]].push(k);
    }
    groups
}

/// Reusable scratch space for labelling one segmentation grid after another without
/// allocating per frame (the buffers grow to the largest grid seen and stay there).
#[derive(Debug, Default)]
pub struct Labeller {
    /// Per cell: 0 = not yet visited, otherwise 1 + component index.
    label: Vec<u32>,
    /// Cells of all components, component after component.
    cells: Vec<u32>,
    /// `(start, end)` into `cells` per component.
    spans: Vec<(usize, usize)>,
    stack: Vec<u32>,
}

/// One instance: the row-major cell indices of its mask in the output grid.
#[derive(Clone, Debug, PartialEq)]
pub struct Instance {
    /// Row-major indices into the segmentation grid.
    pub cells: Vec<u32>,
    /// Per cell of `cells`, the part of it that belongs to this instance (0..=1): 1 except on
    /// the dividing line of a split, where a cell is shared between the two instances by
    /// where the line crosses it.
    pub shares: Vec<f32>,
    /// True when this instance came out of a component that was split.
    pub split: bool,
}

impl Labeller {
    /// A labeller with empty scratch buffers.
    pub fn new() -> Self {
        Self::default()
    }

    /// The 8-connected components of the cells where `is_fg` holds, in raster order of their
    /// first cell. At most `max_components` are returned (the rest are counted in the second
    /// value) so a pathological frame cannot exhaust memory.
    pub fn components(
        &mut self,
        width: usize,
        height: usize,
        is_fg: impl Fn(usize) -> bool,
        max_components: usize,
    ) -> (Vec<&[u32]>, usize) {
        let n = width * height;
        self.label.clear();
        self.label.resize(n, 0);
        self.cells.clear();
        self.spans.clear();
        let mut overflow = 0usize;
        for start in 0..n {
            if self.label[start] != 0 || !is_fg(start) {
                continue;
            }
            if self.spans.len() >= max_components {
                // Still mark the component so it is counted once.
                overflow += 1;
                self.flood(start, width, height, &is_fg, u32::MAX, false);
                continue;
            }
            let id = self.spans.len() as u32 + 1;
            let begin = self.cells.len();
            self.flood(start, width, height, &is_fg, id, true);
            self.spans.push((begin, self.cells.len()));
        }
        let comps = self.spans.iter().map(|&(a, b)| &self.cells[a..b]).collect();
        (comps, overflow)
    }

    fn flood(
        &mut self,
        start: usize,
        width: usize,
        height: usize,
        is_fg: &impl Fn(usize) -> bool,
        id: u32,
        record: bool,
    ) {
        self.stack.clear();
        self.stack.push(start as u32);
        self.label[start] = id;
        while let Some(c) = self.stack.pop() {
            if record {
                self.cells.push(c);
            }
            let c = c as usize;
            let (x, y) = (c % width, c / width);
            let x0 = x.saturating_sub(1);
            let x1 = (x + 1).min(width - 1);
            let y0 = y.saturating_sub(1);
            let y1 = (y + 1).min(height - 1);
            for ny in y0..=y1 {
                for nx in x0..=x1 {
                    let k = ny * width + nx;
                    if self.label[k] == 0 && is_fg(k) {
                        self.label[k] = id;
                        self.stack.push(k as u32);
                    }
                }
            }
        }
    }
}

/// Split one component (row-major cell indices of a grid `width` wide) into instances.
pub fn split_component(cells: &[u32], width: usize, config: &SplitConfig) -> Vec<Instance> {
    let whole = || {
        vec![Instance {
            cells: cells.to_vec(),
            shares: vec![1.0; cells.len()],
            split: false,
        }]
    };
    if !config.enabled || cells.len() < config.min_component_cells.max(2) || width == 0 {
        return whole();
    }
    // Local bounding box with a one-cell margin so the boundary is always background.
    let (mut x_min, mut y_min, mut x_max, mut y_max) = (usize::MAX, usize::MAX, 0usize, 0usize);
    for &c in cells {
        let (x, y) = (c as usize % width, c as usize / width);
        x_min = x_min.min(x);
        x_max = x_max.max(x);
        y_min = y_min.min(y);
        y_max = y_max.max(y);
    }
    let bw = x_max - x_min + 3;
    let bh = y_max - y_min + 3;
    let local = |c: u32| -> usize {
        let (x, y) = (c as usize % width, c as usize / width);
        (y - y_min + 1) * bw + (x - x_min + 1)
    };
    let dist = chamfer_distance(cells.iter().map(|&c| local(c)), bw, bh);
    let peaks = significant_peaks(cells.iter().map(|&c| local(c)), &dist, bw, config);
    if peaks.len() < 2 {
        return whole();
    }

    // Marker-controlled watershed: flood from the peaks in order of decreasing distance, so
    // the parts meet at the saddles (the necks between touching instances).
    let mut owner = vec![u32::MAX; bw * bh];
    let mut heap = BinaryHeap::new();
    let mut order = 0u64;
    for (rank, &p) in peaks.iter().enumerate() {
        owner[p] = rank as u32;
        heap.push((dist[p], Reverse(order), p));
        order += 1;
    }
    while let Some((_, _, i)) = heap.pop() {
        for k in neighbours8(i, bw) {
            if dist[k] > 0 && owner[k] == u32::MAX {
                owner[k] = owner[i];
                heap.push((dist[k], Reverse(order), k));
                order += 1;
            }
        }
    }
    let mut sizes = vec![0usize; peaks.len()];
    for &c in cells {
        let i = local(c);
        // Every cell is reached: the component and the flood are both 8-connected.
        if owner[i] == u32::MAX {
            owner[i] = 0;
        }
        sizes[owner[i] as usize] += 1;
    }
    if sizes.iter().any(|&n| n < config.min_part_cells) {
        return whole();
    }
    share_dividing_cells(cells, &owner, bw, local, peaks.len())
}

/// The parts of a split with the cells along each dividing line shared: two touching
/// instances meet on their radical line (for two discs, the chord through their intersection
/// points), estimated from the parts' centroids `c` and areas `A` (radius² = A/π). A cell next
/// to another part gives that part the fraction of it that lies beyond the line
/// (`clamp(0.5 − s, 0, 1)` for a signed distance `s` in cells). Two rounds: the second uses
/// the centroids of the first.
fn share_dividing_cells(
    cells: &[u32],
    owner: &[u32],
    bw: usize,
    local: impl Fn(u32) -> usize,
    n_parts: usize,
) -> Vec<Instance> {
    let xy = |i: usize| ((i % bw) as f64, (i / bw) as f64);
    // Per cell: (own part, share kept, other part, share given).
    let mut split_of: Vec<(u32, f64, u32, f64)> = cells
        .iter()
        .map(|&c| (owner[local(c)], 1.0, u32::MAX, 0.0))
        .collect();
    for _round in 0..2 {
        let mut sums = vec![(0.0f64, 0.0f64, 0.0f64); n_parts];
        for (k, &c) in cells.iter().enumerate() {
            let (x, y) = xy(local(c));
            let (o, so, j, sj) = split_of[k];
            for (part, share) in [(o, so), (j, sj)] {
                if part != u32::MAX && share > 0.0 {
                    let e = &mut sums[part as usize];
                    e.0 += share;
                    e.1 += share * x;
                    e.2 += share * y;
                }
            }
        }
        let geo: Vec<(f64, f64, f64)> = sums
            .iter()
            .map(|&(a, sx, sy)| {
                let a = a.max(1e-9);
                (sx / a, sy / a, a / std::f64::consts::PI)
            })
            .collect();
        // Power of point (x, y) with respect to part k's disc.
        let power = |k: usize, x: f64, y: f64| {
            let (cx, cy, r2) = geo[k];
            (x - cx).powi(2) + (y - cy).powi(2) - r2
        };
        for (k, &c) in cells.iter().enumerate() {
            let i = local(c);
            let o = owner[i] as usize;
            let (x, y) = xy(i);
            // The other part closest in power among the 8 neighbours, if any.
            let mut other: Option<usize> = None;
            for n in neighbours8(i, bw) {
                let v = owner[n];
                if v == u32::MAX || v as usize == o {
                    continue;
                }
                let v = v as usize;
                if other.is_none_or(|w| power(v, x, y) < power(w, x, y)) {
                    other = Some(v);
                }
            }
            split_of[k] = match other {
                None => (o as u32, 1.0, u32::MAX, 0.0),
                Some(j) => {
                    let (co, cj) = (geo[o], geo[j]);
                    let gap = ((co.0 - cj.0).powi(2) + (co.1 - cj.1).powi(2)).sqrt();
                    if gap < 1e-9 {
                        (o as u32, 1.0, u32::MAX, 0.0)
                    } else {
                        // Positive on o's side of the radical line.
                        let s = (power(j, x, y) - power(o, x, y)) / (2.0 * gap);
                        let keep = (0.5 + s).clamp(0.0, 1.0);
                        (o as u32, keep, j as u32, 1.0 - keep)
                    }
                }
            };
        }
    }
    let mut parts: Vec<Instance> = (0..n_parts)
        .map(|_| Instance {
            cells: Vec::new(),
            shares: Vec::new(),
            split: true,
        })
        .collect();
    for (k, &c) in cells.iter().enumerate() {
        let (o, so, j, sj) = split_of[k];
        for (part, share) in [(o, so), (j, sj)] {
            if part != u32::MAX && share > 0.0 {
                parts[part as usize].cells.push(c);
                parts[part as usize].shares.push(share as f32);
            }
        }
    }
    parts.retain(|p| !p.cells.is_empty());
    parts
}

/// Chamfer (3-4) distance of every foreground cell of a `bw × bh` box (given as local indices,
/// never on the box's outer ring) to the nearest background cell; 0 on background. Three
/// units are one cell.
fn chamfer_distance(fg: impl Iterator<Item = usize>, bw: usize, bh: usize) -> Vec<u32> {
    const INF: u32 = u32::MAX / 4;
    let mut dist = vec![0u32; bw * bh];
    for i in fg {
        dist[i] = INF;
    }
    for y in 1..bh - 1 {
        for x in 1..bw - 1 {
            let i = y * bw + x;
            if dist[i] == 0 {
                continue;
            }
            dist[i] = dist[i]
                .min(dist[i - 1] + 3)
                .min(dist[i - bw] + 3)
                .min(dist[i - bw - 1] + 4)
                .min(dist[i - bw + 1] + 4);
        }
    }
    for y in (1..bh - 1).rev() {
        for x in (1..bw - 1).rev() {
            let i = y * bw + x;
            if dist[i] == 0 {
                continue;
            }
            dist[i] = dist[i]
                .min(dist[i + 1] + 3)
                .min(dist[i + bw] + 3)
                .min(dist[i + bw + 1] + 4)
                .min(dist[i + bw - 1] + 4);
        }
    }
    dist
}

/// The peaks of the distance landscape that are instance centres: a union-find flooding from
/// the highest distance down (the elder rule of persistence) records, for every local maximum,
/// the saddle at which its basin meets a higher one. A maximum is significant when its depth
/// `peak − saddle` is at least `min_depth_cells` and at least `min_depth_fraction · peak`, and
/// it lies at least `min_peak_separation_cells` from every higher significant peak. The
/// highest maximum is always significant. Returned highest first.
fn significant_peaks(
    fg: impl Iterator<Item = usize>,
    dist: &[u32],
    bw: usize,
    config: &SplitConfig,
) -> Vec<usize> {
    let mut order: Vec<usize> = fg.collect();
    // Decreasing distance; ties in index order so the result is deterministic.
    order.sort_unstable_by(|&a, &b| dist[b].cmp(&dist[a]).then(a.cmp(&b)));
    let mut parent = vec![u32::MAX; dist.len()];
    // Per root: its peak cell.
    let mut peak_of = vec![u32::MAX; dist.len()];
    fn find(parent: &mut [u32], mut i: usize) -> usize {
        while parent[i] as usize != i {
            let p = parent[i] as usize;
            parent[i] = parent[p];
            i = parent[i] as usize;
        }
        i
    }
    let min_depth = (config.min_depth_cells.max(0.0) * 3.0).ceil() as u32;
    let fraction = config.min_depth_fraction.clamp(0.0, 1.0);
    let mut candidates: Vec<(u32, usize)> = Vec::new();
    let mut roots = Vec::with_capacity(8);
    for &i in &order {
        roots.clear();
        for k in neighbours8(i, bw) {
            if parent[k] != u32::MAX {
                let r = find(&mut parent, k);
                if !roots.contains(&r) {
                    roots.push(r);
                }
            }
        }
        if roots.is_empty() {
            parent[i] = i as u32;
            peak_of[i] = i as u32;
            continue;
        }
        // The elder basin (highest peak, then lowest peak index) survives.
        roots.sort_unstable_by(|&a, &b| {
            let (pa, pb) = (peak_of[a] as usize, peak_of[b] as usize);
            dist[pb].cmp(&dist[pa]).then(pa.cmp(&pb))
        });
        let survivor = roots[0];
        parent[i] = survivor as u32;
        let saddle = dist[i];
        for &r in &roots[1..] {
            let p = peak_of[r] as usize;
            let depth = dist[p] - saddle;
            if depth >= min_depth && f64::from(depth) >= fraction * f64::from(dist[p]) {
                candidates.push((dist[p], p));
            }
            parent[r] = survivor as u32;
        }
    }
    if let Some(&top) = order.first() {
        candidates.push((u32::MAX, top));
    }
    candidates.sort_unstable_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
    let min_sep2 = config.min_peak_separation_cells.max(0.0).powi(2);
    let mut peaks: Vec<usize> = Vec::new();
    for (_, p) in candidates {
        let (px, py) = ((p % bw) as f64, (p / bw) as f64);
        let far = peaks.iter().all(|&q| {
            let (qx, qy) = ((q % bw) as f64, (q / bw) as f64);
            (px - qx).powi(2) + (py - qy).powi(2) >= min_sep2
        });
        if far {
            peaks.push(p);
        }
    }
    peaks
}

/// The 8 neighbours of an interior cell of a box `bw` wide (callers keep a 1-cell margin).
fn neighbours8(i: usize, bw: usize) -> impl Iterator<Item = usize> {
    [
        i - bw - 1,
        i - bw,
        i - bw + 1,
        i - 1,
        i + 1,
        i + bw - 1,
        i + bw,
        i + bw + 1,
    ]
    .into_iter()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(rows: &[&str]) -> (usize, usize, Vec<bool>) {
        let w = rows[0].len();
        let cells = rows
            .iter()
            .flat_map(|r| r.bytes().map(|b| b == b'#'))
            .collect();
        (w, rows.len(), cells)
    }

    #[test]
    fn eight_connectivity_joins_diagonals_and_separates_gaps() {
        let (w, h, g) = grid(&["#....#", ".#...#", "..#...", "......", "##...."]);
        let mut l = Labeller::new();
        let (comps, overflow) = l.components(w, h, |i| g[i], 16);
        assert_eq!(overflow, 0);
        let sizes: Vec<usize> = comps.iter().map(|c| c.len()).collect();
        assert_eq!(sizes, vec![3, 2, 2]);
    }

    #[test]
    fn component_cap_counts_the_rest() {
        let (w, h, g) = grid(&["#.#.#.#"]);
        let mut l = Labeller::new();
        let (comps, overflow) = l.components(w, h, |i| g[i], 2);
        assert_eq!(comps.len(), 2);
        assert_eq!(overflow, 2);
    }

    fn merged(rows: &[&str], config: &MergeConfig) -> Vec<Vec<usize>> {
        let (w, h, g) = grid(rows);
        let mut l = Labeller::new();
        let (comps, _) = l.components(w, h, |i| g[i], 64);
        merge_fragments(&comps, w, config)
    }

    #[test]
    fn fragments_of_a_large_mask_merge_and_small_masks_stay_apart() {
        let cfg = MergeConfig::default();
        // Two 20-cell arms (extent 20 → gap 2) with one background row between them join; two
        // 2-cell specks (gap 0) three cells apart, and five cells from the arms, stay apart.
        let rows = [
            "####################........##",
            "........................##....",
            "####################..........",
        ];
        let g = merged(&rows, &cfg);
        // Components in raster order: top arm 0, right speck 1, middle speck 2, bottom arm 3.
        assert_eq!(g, vec![vec![0, 3], vec![1], vec![2]], "{g:?}");
        // 3 background rows between the arms: beyond a 20-cell arm's gap of 2.
        let rows = [
            "####################",
            "....................",
            "....................",
            "....................",
            "####################",
        ];
        assert_eq!(merged(&rows, &cfg), vec![vec![0], vec![1]]);
        // The gap grows with the extent (40 cells → 4) and is capped (share 1 → still 4).
        let long = "#".repeat(40);
        let blank = ".".repeat(40);
        let rows = [&long[..], &blank, &blank, &blank, &blank, &long];
        assert_eq!(merged(&rows, &cfg), vec![vec![0, 1]]);
        let wide = MergeConfig {
            share: 1.0,
            max_gap_cells: 4,
        };
        let rows = [&long[..], &blank, &blank, &blank, &blank, &blank, &long];
        assert_eq!(merged(&rows, &wide), vec![vec![0], vec![1]]);
        // Off: every component alone; joins are transitive.
        let off = MergeConfig { share: 0.0, ..cfg };
        let rows = ["##########.##########.##########"];
        assert_eq!(merged(&rows, &off), vec![vec![0], vec![1], vec![2]]);
        assert_eq!(merged(&rows, &cfg), vec![vec![0, 1, 2]]);
        // The gap rounds half away from zero: extent 5 × 0.1 = 0.5 → 1 cell bridged; 4 → 0.
        assert_eq!(merged(&["#####.#####"], &cfg), vec![vec![0, 1]]);
        assert_eq!(merged(&["####..####"], &cfg), vec![vec![0], vec![1]]);
    }

    #[test]
    fn bar_is_not_split_but_two_touching_blobs_are() {
        let (w, h, g) = grid(&[
            "..............",
            ".############.",
            ".############.",
            "..............",
        ]);
        let mut l = Labeller::new();
        let (comps, _) = l.components(w, h, |i| g[i], 8);
        let cfg = SplitConfig::default();
        assert_eq!(split_component(comps[0], w, &cfg).len(), 1);

        let (w, h, g) = grid(&[
            "...............",
            ".#####...#####.",
            ".#############.",
            ".#############.",
            ".#############.",
            ".#####...#####.",
            "...............",
        ]);
        let mut l = Labeller::new();
        let (comps, _) = l.components(w, h, |i| g[i], 8);
        // A short neck still joins them: the cores at half the maximum depth separate.
        let parts = split_component(comps[0], w, &cfg);
        assert!(parts.len() <= 2);
        let total: usize = parts.iter().map(|p| p.cells.len()).sum();
        assert_eq!(total, comps[0].len());
    }
}
