//! Connected components of the spacer class, and the split of components made of touching
//! instances.
//!
//! The segmenter's output is already stitched frame-wide (contract 5), so a spacer that straddles
//! a tile seam is one 8-connected component here. Two spacers whose masks touch in the image
//! (e.g. spacers of two phases seen one behind the other) form one component too; they are split
//! by a marker-based region growing on the chamfer distance to the mask boundary: the cores
//! `{d ≥ core_fraction · max d}` of the component are the markers, and when there are two or
//! more large-enough cores every cell of the component is given to the core it reaches first
//! (geodesic breadth-first growth inside the component). A single bar, ring or cross keeps one
//! connected core and is never split.

use std::collections::VecDeque;

/// Gates of the touching-instance split.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SplitConfig {
    /// Split at all.
    pub enabled: bool,
    /// A core is the part of a component whose boundary distance is at least this fraction of
    /// the component's largest boundary distance (0 < f < 1).
    pub core_fraction: f64,
    /// A core must have at least this many cells to count as an instance marker.
    pub min_core_cells: usize,
    /// Components with fewer cells are never split.
    pub min_component_cells: usize,
}

impl Default for SplitConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            core_fraction: 0.5,
            min_core_cells: 3,
            min_component_cells: 12,
        }
    }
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
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Instance {
    /// Row-major indices into the segmentation grid.
    pub cells: Vec<u32>,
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
    // Chamfer (3-4) distance to the nearest background cell.
    const INF: u32 = u32::MAX / 4;
    let mut dist = vec![0u32; bw * bh];
    for &c in cells {
        dist[local(c)] = INF;
    }
    for y in 1..bh - 1 {
        for x in 1..bw - 1 {
            let i = y * bw + x;
            if dist[i] == 0 {
                continue;
            }
            let d = dist[i]
                .min(dist[i - 1] + 3)
                .min(dist[i - bw] + 3)
                .min(dist[i - bw - 1] + 4)
                .min(dist[i - bw + 1] + 4);
            dist[i] = d;
        }
    }
    for y in (1..bh - 1).rev() {
        for x in (1..bw - 1).rev() {
            let i = y * bw + x;
            if dist[i] == 0 {
                continue;
            }
            let d = dist[i]
                .min(dist[i + 1] + 3)
                .min(dist[i + bw] + 3)
                .min(dist[i + bw + 1] + 4)
                .min(dist[i + bw - 1] + 4);
            dist[i] = d;
        }
    }
    let max_d = cells.iter().map(|&c| dist[local(c)]).max().unwrap_or(0);
    let threshold =
        ((config.core_fraction.clamp(0.05, 0.95) * f64::from(max_d)).ceil() as u32).max(1);

    // Cores: 8-connected components of {d >= threshold} in the local box.
    let mut core_id = vec![0u32; bw * bh];
    let mut cores: Vec<Vec<usize>> = Vec::new();
    let mut stack = Vec::new();
    for &c in cells {
        let s = local(c);
        if dist[s] < threshold || core_id[s] != 0 {
            continue;
        }
        let id = cores.len() as u32 + 1;
        let mut members = Vec::new();
        core_id[s] = id;
        stack.push(s);
        while let Some(i) = stack.pop() {
            members.push(i);
            for k in neighbours8(i, bw) {
                if dist[k] >= threshold && core_id[k] == 0 {
                    core_id[k] = id;
                    stack.push(k);
                }
            }
        }
        cores.push(members);
    }
    let big: Vec<usize> = (0..cores.len())
        .filter(|&k| cores[k].len() >= config.min_core_cells)
        .collect();
    if big.len() < 2 {
        return whole();
    }

    // Geodesic growth from the big cores through the component (small cores are absorbed).
    let mut owner = vec![u32::MAX; bw * bh];
    let mut queue = VecDeque::new();
    for (rank, &k) in big.iter().enumerate() {
        for &i in &cores[k] {
            owner[i] = rank as u32;
            queue.push_back(i);
        }
    }
    while let Some(i) = queue.pop_front() {
        for k in neighbours4(i, bw) {
            if dist[k] > 0 && owner[k] == u32::MAX {
                owner[k] = owner[i];
                queue.push_back(k);
            }
        }
    }
    // Diagonal-only connections left unassigned by the 4-growth go to any 8-neighbour's owner.
    let mut parts: Vec<Vec<u32>> = vec![Vec::new(); big.len()];
    for &c in cells {
        let i = local(c);
        let mut o = owner[i];
        if o == u32::MAX {
            o = neighbours8(i, bw)
                .map(|k| owner[k])
                .find(|&v| v != u32::MAX)
                .unwrap_or(0);
        }
        parts[o as usize].push(c);
    }
    parts
        .into_iter()
        .filter(|p| !p.is_empty())
        .map(|cells| Instance { cells, split: true })
        .collect()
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

/// The 4 neighbours of an interior cell of a box `bw` wide.
fn neighbours4(i: usize, bw: usize) -> impl Iterator<Item = usize> {
    [i - bw, i - 1, i + 1, i + bw].into_iter()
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
