//! Logits of one tile → classes and the spacer and conductor probabilities of the frame cells it owns.

use super::NUM_CLASSES;
use super::tiling::Tile;

/// One decoded output cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Cell {
    /// Argmax class.
    pub class: u8,
    /// `P(spacer)·255`, rounded.
    pub spacer_prob: u8,
    /// `P(conductor)·255`, rounded.
    pub conductor_prob: u8,
}

/// The background cell with probabilities 0: what non-finite logits decode to.
const NOTHING: Cell = Cell {
    class: 0,
    spacer_prob: 0,
    conductor_prob: 0,
};

/// Decoded class and probabilities for one cell from its three logits.
///
/// Argmax with ties going to the lower class index (as numpy's `argmax`), and a softmax
/// computed with the maximum subtracted so large logits cannot overflow. Non-finite logits
/// decode as background with probability 0.
#[inline]
pub fn decode_cell(logits: [f32; NUM_CLASSES]) -> Cell {
    if logits.iter().any(|l| !l.is_finite()) {
        return NOTHING;
    }
    let mut best = 0usize;
    for c in 1..NUM_CLASSES {
        if logits[c] > logits[best] {
            best = c;
        }
    }
    let m = logits[best];
    let e = logits.map(|l| (l - m).exp());
    let sum = e[0] + e[1] + e[2];
    let to_u8 = |p: f32| (p * 255.0).round().clamp(0.0, 255.0) as u8;
    Cell {
        class: best as u8,
        spacer_prob: to_u8(e[2] / sum),
        conductor_prob: to_u8(e[1] / sum),
    }
}

/// The frame-sized buffers a tile's cells are written into (`out_width` cells per row).
pub struct CellBuffers<'a> {
    /// Classes.
    pub classes: &'a mut [u8],
    /// `P(spacer)·255`.
    pub spacer_prob: &'a mut [u8],
    /// `P(conductor)·255`.
    pub conductor_prob: &'a mut [u8],
}

/// Writes the owned cells of `tile` from its planar logits `[3, tile_h_cells, tile_w_cells]`
/// into the frame-sized buffers (`out_width` cells per row).
pub fn write_tile(
    logits: &[f32],
    tile_w_cells: usize,
    tile_h_cells: usize,
    tile: &Tile,
    stride: u32,
    out_width: usize,
    out: &mut CellBuffers<'_>,
) {
    let plane = tile_w_cells * tile_h_cells;
    if logits.len() < NUM_CLASSES * plane {
        return;
    }
    let col0 = (tile.x_px / stride) as usize;
    let row0 = (tile.y_px / stride) as usize;
    for row in tile.row_begin as usize..tile.row_end as usize {
        let Some(tr) = row.checked_sub(row0).filter(|&r| r < tile_h_cells) else {
            continue;
        };
        for col in tile.col_begin as usize..tile.col_end as usize {
            let Some(tc) = col.checked_sub(col0).filter(|&c| c < tile_w_cells) else {
                continue;
            };
            let k = tr * tile_w_cells + tc;
            let cell = decode_cell([logits[k], logits[plane + k], logits[2 * plane + k]]);
            let o = row * out_width + col;
            if let (Some(c), Some(p), Some(q)) = (
                out.classes.get_mut(o),
                out.spacer_prob.get_mut(o),
                out.conductor_prob.get_mut(o),
            ) {
                *c = cell.class;
                *p = cell.spacer_prob;
                *q = cell.conductor_prob;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn argmax_and_probability() {
        let even = Cell {
            class: 0,
            spacer_prob: 85,
            conductor_prob: 85,
        };
        assert_eq!(decode_cell([0.0, 0.0, 0.0]), even);
        let wire = decode_cell([0.0, 5.0, 0.0]);
        assert_eq!(
            (wire.class, wire.conductor_prob, wire.spacer_prob),
            (1, 252, 2)
        );
        let c = decode_cell([-3.0, 1.0, 9.0]);
        assert_eq!((c.class, c.spacer_prob, c.conductor_prob), (2, 255, 0));
        assert_eq!(decode_cell([1e30, 1e30, 1e30]), even);
        assert_eq!(decode_cell([f32::NAN, 0.0, 1.0]), NOTHING);
        assert_eq!(decode_cell([f32::INFINITY, 0.0, 1.0]), NOTHING);
    }

    #[test]
    fn owned_cells_land_in_place() {
        // 2x2-cell tile at input (4, 2) with stride 2 → cells (2..4, 1..3) of a 5x4-cell frame.
        let tile = Tile {
            x_px: 4,
            y_px: 2,
            col_begin: 2,
            col_end: 4,
            row_begin: 1,
            row_end: 3,
        };
        let mut logits = vec![0.0f32; 12];
        logits[8 + 3] = 10.0; // spacer at tile cell (1, 1)
        logits[4] = 10.0; // conductor at tile cell (0, 0)
        let mut classes = vec![9u8; 20];
        let mut prob = vec![9u8; 20];
        let mut wire = vec![9u8; 20];
        let mut out = CellBuffers {
            classes: &mut classes,
            spacer_prob: &mut prob,
            conductor_prob: &mut wire,
        };
        write_tile(&logits, 2, 2, &tile, 2, 5, &mut out);
        assert_eq!(classes[5 + 2], 1);
        assert_eq!(wire[5 + 2], 255);
        assert_eq!(wire[2 * 5 + 3], 0);
        assert_eq!(classes[2 * 5 + 3], 2);
        assert_eq!(prob[2 * 5 + 3], 255);
        assert_eq!(classes[5 + 3], 0);
        assert_eq!(classes[0], 9, "cells outside the tile are untouched");
    }
}
