//! Overlapping tiles over a frame, and which output cells each tile owns.
//!
//! Along each axis the tiles start every `tile − overlap` pixels, the last one is pulled back so
//! that it ends at the frame edge, and every tile origin is a multiple of the output stride so
//! the tile's output cells line up with the frame's. Where two tiles overlap, the boundary
//! between what each owns is the middle of the overlap, so a cell is always taken from the tile
//! in which it lies further from the border. A frame shorter than a tile gets one tile of the
//! frame's size rounded up to 16 pixels; pixels past the frame edge are edge-replicated.

use super::config::TILE_MULTIPLE_PX;

/// One tile's place along one axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AxisTile {
    /// First input pixel of the tile (may be followed by padding past the frame edge).
    pub start_px: u32,
    /// First output cell this tile owns (frame cell index).
    pub own_begin_cell: u32,
    /// One past the last output cell this tile owns.
    pub own_end_cell: u32,
}

/// The tiles along one axis.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AxisPlan {
    /// Tile length used on this axis in input pixels.
    pub tile_px: u32,
    /// Tiles in order.
    pub tiles: Vec<AxisTile>,
    /// Output cells along the axis (`ceil(len / stride)`).
    pub cells: u32,
}

fn round_up(v: u32, m: u32) -> u32 {
    v.div_ceil(m) * m
}

/// Plans one axis of `len_px` pixels (> 0) with tiles of at most `tile_px` (multiple of 16),
/// `overlap_px` overlap and output `stride` (divides 16).
pub fn plan_axis(len_px: u32, tile_px: u32, overlap_px: u32, stride: u32) -> AxisPlan {
    let stride = stride.max(1);
    let tile = tile_px.min(round_up(len_px.max(1), TILE_MULTIPLE_PX));
    let cells = len_px.div_ceil(stride);
    let step = (tile - overlap_px.min(tile / 2)).max(stride);
    let mut starts = Vec::new();
    let mut p = 0u32;
    loop {
        if p + tile >= len_px {
            // Last tile: end at the frame edge, origin rounded to the stride (a few padded
            // pixels past the edge at most), never before the previous origin.
            let last = round_up(len_px.saturating_sub(tile), stride);
            match starts.last() {
                Some(&prev) if last <= prev => {}
                _ => starts.push(last),
            }
            break;
        }
        starts.push(p);
        p += step;
    }
    let mut tiles = Vec::with_capacity(starts.len());
    for (k, &start) in starts.iter().enumerate() {
        let own_begin_cell = if k == 0 {
            0
        } else {
            let prev_end = starts[k - 1] + tile;
            ((start + prev_end) / 2) / stride
        };
        let own_end_cell = if k + 1 == starts.len() {
            cells
        } else {
            let next = starts[k + 1];
            ((next + start + tile) / 2) / stride
        };
        tiles.push(AxisTile {
            start_px: start,
            own_begin_cell,
            own_end_cell,
        });
    }
    AxisPlan {
        tile_px: tile,
        tiles,
        cells,
    }
}

/// A tile of a frame: its origin and the output cells it owns.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tile {
    /// Origin column in input pixels.
    pub x_px: u32,
    /// Origin row in input pixels.
    pub y_px: u32,
    /// Owned output columns `[col_begin, col_end)`.
    pub col_begin: u32,
    /// See `col_begin`.
    pub col_end: u32,
    /// Owned output rows `[row_begin, row_end)`.
    pub row_begin: u32,
    /// See `row_begin`.
    pub row_end: u32,
}

/// All tiles of a frame, row-major.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TileGrid {
    /// Tile width in input pixels.
    pub tile_w_px: u32,
    /// Tile height in input pixels.
    pub tile_h_px: u32,
    /// Output width in cells.
    pub out_width: u32,
    /// Output height in cells.
    pub out_height: u32,
    /// The tiles.
    pub tiles: Vec<Tile>,
}

impl TileGrid {
    /// Plans a `width_px × height_px` frame.
    pub fn new(width_px: u32, height_px: u32, tile_px: u32, overlap_px: u32, stride: u32) -> Self {
        let xs = plan_axis(width_px, tile_px, overlap_px, stride);
        let ys = plan_axis(height_px, tile_px, overlap_px, stride);
        let mut tiles = Vec::with_capacity(xs.tiles.len() * ys.tiles.len());
        for ty in &ys.tiles {
            for tx in &xs.tiles {
                tiles.push(Tile {
                    x_px: tx.start_px,
                    y_px: ty.start_px,
                    col_begin: tx.own_begin_cell,
                    col_end: tx.own_end_cell,
                    row_begin: ty.own_begin_cell,
                    row_end: ty.own_end_cell,
                });
            }
        }
        Self {
            tile_w_px: xs.tile_px,
            tile_h_px: ys.tile_px,
            out_width: xs.cells,
            out_height: ys.cells,
            tiles,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_axis(len: u32, tile: u32, overlap: u32, stride: u32) {
        let plan = plan_axis(len, tile, overlap, stride);
        assert_eq!(plan.cells, len.div_ceil(stride));
        let cells_per_tile = plan.tile_px / stride;
        let mut next = 0;
        for t in &plan.tiles {
            assert_eq!(t.start_px % stride, 0, "{plan:?}");
            assert_eq!(
                t.own_begin_cell, next,
                "owned ranges must tile the axis: {plan:?}"
            );
            assert!(t.own_end_cell > t.own_begin_cell, "{plan:?}");
            let first = t.start_px / stride;
            assert!(t.own_begin_cell >= first && t.own_end_cell <= first + cells_per_tile);
            // A cell owned by a tile lies at least overlap/2 - stride from its inner borders.
            if t.own_begin_cell > 0 {
                assert!((t.own_begin_cell - first) * stride + stride >= overlap / 2);
            }
            next = t.own_end_cell;
        }
        assert_eq!(next, plan.cells);
        // Padding past the edge is less than a stride except for short frames.
        let last = plan.tiles.last().unwrap();
        if len >= plan.tile_px {
            assert!(last.start_px + plan.tile_px < len + stride);
        }
    }

    #[test]
    fn axes_are_covered_exactly_once() {
        for len in [
            1, 15, 16, 17, 255, 256, 257, 511, 512, 1000, 2160, 3840, 4001,
        ] {
            for (tile, overlap) in [(256, 32), (512, 32), (512, 0), (128, 48)] {
                for stride in [1, 2, 4] {
                    check_axis(len, tile, overlap, stride);
                }
            }
        }
    }

    #[test]
    fn four_k_grid() {
        let g = TileGrid::new(3840, 2160, 512, 32, 2);
        assert_eq!((g.out_width, g.out_height), (1920, 1080));
        // 3840: origins 0, 480, …, 2880, 3328 → 8; 2160: 0, 480, 960, 1440, 1648 → 5.
        assert_eq!(g.tiles.len(), 8 * 5);
        assert_eq!(g.tiles.last().unwrap().x_px, 3328);
        assert_eq!(g.tiles.last().unwrap().y_px, 1648);
        let owned: u64 = g
            .tiles
            .iter()
            .map(|t| u64::from(t.col_end - t.col_begin) * u64::from(t.row_end - t.row_begin))
            .sum();
        assert_eq!(owned, 1920 * 1080);
    }

    #[test]
    fn small_frame_gets_one_padded_tile() {
        let g = TileGrid::new(100, 40, 512, 32, 2);
        assert_eq!((g.tile_w_px, g.tile_h_px), (112, 48));
        assert_eq!(g.tiles.len(), 1);
        assert_eq!((g.out_width, g.out_height), (50, 20));
    }
}
