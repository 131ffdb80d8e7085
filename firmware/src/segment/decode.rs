//! Logits of one tile → classes and spacer probabilities of the frame cells it owns.

use super::NUM_CLASSES;
use super::tiling::Tile;

/// Decoded class and `P(spacer)·255` for one cell from its three logits.
///
/// Argmax with ties going to the lower class index (as numpy's `argmax`), and a softmax
/// computed with the maximum subtracted so large logits cannot overflow. Non-finite logits
/// decode as background with probability 0.
#[inline]
pub fn decode_cell(logits: [f32; NUM_CLASSES]) -> (u8, u8) {
    if logits.iter().any(|l| !l.is_finite()) {
        return (0, 0);
    }
    let mut best = 0usize;
    for c in 1..NUM_CLASSES {
        if logits[c] > logits[best] {
            best = c;
        }
    }
    let m = logits[best];
    let e = logits.map(|l| (l - m).exp());
    let p_spacer = e[2] / (e[0] + e[1] + e[2]);
    (
        best as u8,
        (p_spacer * 255.0).round().clamp(0.0, 255.0) as u8,
    )
}

/// Writes the owned cells of `tile` from its planar logits `[3, tile_h_cells, tile_w_cells]`
/// into the frame-sized `classes` / `spacer_prob` buffers (`out_width` cells per row).
#[allow(clippy::too_many_arguments)]
pub fn write_tile(
    logits: &[f32],
    tile_w_cells: usize,
    tile_h_cells: usize,
    tile: &Tile,
    stride: u32,
    out_width: usize,
    classes: &mut [u8],
    spacer_prob: &mut [u8],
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
            let (class, prob) = decode_cell([logits[k], logits[plane + k], logits[2 * plane + k]]);
            let o = row * out_width + col;
            if let (Some(c), Some(p)) = (classes.get_mut(o), spacer_prob.get_mut(o)) {
                *c = class;
                *p = prob;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn argmax_and_probability() {
        assert_eq!(decode_cell([0.0, 0.0, 0.0]), (0, 85));
        assert_eq!(decode_cell([0.0, 5.0, 0.0]).0, 1);
        let (c, p) = decode_cell([-3.0, 1.0, 9.0]);
        assert_eq!(c, 2);
        assert_eq!(p, 255);
        assert_eq!(decode_cell([1e30, 1e30, 1e30]), (0, 85));
        assert_eq!(decode_cell([f32::NAN, 0.0, 1.0]), (0, 0));
        assert_eq!(decode_cell([f32::INFINITY, 0.0, 1.0]), (0, 0));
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
        write_tile(&logits, 2, 2, &tile, 2, 5, &mut classes, &mut prob);
        assert_eq!(classes[5 + 2], 1);
        assert_eq!(classes[2 * 5 + 3], 2);
        assert_eq!(prob[2 * 5 + 3], 255);
        assert_eq!(classes[5 + 3], 0);
        assert_eq!(classes[0], 9, "cells outside the tile are untouched");
    }
}
