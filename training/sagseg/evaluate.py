"""Evaluation of an ONNX segmenter on the held-out tiles, with pycocotools.

Post-processing mirrors the onboard pipeline (firmware, `ExtractConfig::default()`): argmax
classes and P(spacer) at stride 2 → 8-connected components of the spacer class (≥ 2 cells =
8 px; the fragments of one spacer merged where the image's symmetry confirms it, `merge_groups`) → centroid weighted by P(spacer) over the component → false-detection filter "at least
`filter_min_cells` conductor cells (8 = 32 px) within `filter_radius_px` (48 px) plus half the
mask's larger bounding-box side of the centroid", or `FILTER_MIN_CELLS_CONFIRMED` (1 = 4 px) where
the symmetry refinement succeeds → each kept detection's centre moved to the
image's centre of point symmetry (`refine_centroid`, as `firmware/src/spacers/symmetry.rs`) →
detections. Not mirrored: the onboard split of touching instances (rare on single tiles).
"""

from __future__ import annotations

from collections import deque

import numpy as np
import onnxruntime as ort
from pycocotools import mask as mask_util
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from .data import cell_labels

STRIDE = 2


# onnxruntime (≥ 1.2x) graph transformers that change what a quantized graph computes.
# `WeightBiasQuantization` quantizes the float weights and bias of every Conv fed by a
# DequantizeLinear to int8: in the int8 model it turns the depthwise convs and the logits head,
# which the graph (and tract) run in float, into int8 ones, and tract and onnxruntime then
# disagree on 0.5 % of the argmax cells. With it disabled onnxruntime computes the graph as
# written. Every onnxruntime session of the project (evaluation, fixtures, benchmark, tests) is
# made by `session`.
ORT_DISABLED_OPTIMIZERS = ["WeightBiasQuantization"]


def session(model: str | bytes, threads: int = 2, as_written: bool = True) -> ort.InferenceSession:
    """CPU session of a model file (or serialized model); `as_written=False` keeps onnxruntime's
    default transformers (for comparison only)."""
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    return ort.InferenceSession(model, so, providers=["CPUExecutionProvider"],
                                disabled_optimizers=ORT_DISABLED_OPTIMIZERS if as_written else [])


def run_logits(sess: ort.InferenceSession, images: np.ndarray, batch: int = 8) -> np.ndarray:
    outs = []
    for i in range(0, len(images), batch):
        x = images[i : i + batch].astype(np.float32).transpose(0, 3, 1, 2) / 255.0
        outs.append(sess.run(None, {"image": x})[0])
    return np.concatenate(outs)


def decode(logits: np.ndarray):
    """N×3×h×w logits → (classes u8, spacer_prob u8) as the firmware decodes them."""
    m = logits.max(axis=1, keepdims=True)
    e = np.exp(logits - m)
    p = e / e.sum(axis=1, keepdims=True)
    classes = logits.argmax(axis=1).astype(np.uint8)
    prob = np.clip(np.round(p[:, 2] * 255.0), 0, 255).astype(np.uint8)
    return classes, prob


def components(mask: np.ndarray):
    """8-connected components of a boolean map → list of (rows, cols) index arrays."""
    h, w = mask.shape
    seen = np.zeros_like(mask, bool)
    comps = []
    for r0, c0 in zip(*np.nonzero(mask)):
        if seen[r0, c0]:
            continue
        q = deque([(r0, c0)])
        seen[r0, c0] = True
        rr, cc = [], []
        while q:
            r, c = q.popleft()
            rr.append(r)
            cc.append(c)
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    nr, nc = r + dr, c + dc
                    if 0 <= nr < h and 0 <= nc < w and mask[nr, nc] and not seen[nr, nc]:
                        seen[nr, nc] = True
                        q.append((nr, nc))
        comps.append((np.array(rr), np.array(cc)))
    return comps


# Fragment merge, as `firmware/src/spacers/components.rs` (`MergeConfig::default()`).
MERGE_SHARE = 0.1
MERGE_MAX_GAP = 4


def merge_groups(comps, share: float = MERGE_SHARE, max_gap: int = MERGE_MAX_GAP):
    """Groups of component indices (lists, ascending) that may be one spacer: components a and b
    join when their cells come within max(g_a, g_b) background cells of each other (chessboard),
    g = min(max_gap, round(share × extent in cells)) rounded half away from zero, transitively — the
    fragments of a large near spacer join, small far spacers (g = 0) stay apart. `detections` keeps a
    merged group only where the image's point symmetry confirms its centre (the firmware's
    `merge_fragments` and `extract`; session 17, `models/notes.md`)."""
    n = len(comps)
    if n < 2 or share <= 0 or max_gap <= 0:
        return [[k] for k in range(n)]
    boxes = [(cc.min(), cc.max(), rr.min(), rr.max()) for rr, cc in comps]
    gaps = [min(max_gap, int(np.floor(share * (1 + max(x1 - x0, y1 - y0)) + 0.5))) for x0, x1, y0, y1 in boxes]
    parent = list(range(n))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a in range(n):
        for b in range(a + 1, n):
            reach = max(gaps[a], gaps[b]) + 1
            if reach == 1 or find(a) == find(b):
                continue
            (ax0, ax1, ay0, ay1), (bx0, bx1, by0, by1) = boxes[a], boxes[b]
            if max(bx0 - ax1, ax0 - bx1, by0 - ay1, ay0 - by1) > reach:
                continue
            (ra, ca), (rb, cb) = comps[a], comps[b]
            d = np.maximum(np.abs(ra[:, None] - rb[None, :]), np.abs(ca[:, None] - cb[None, :]))
            if d.min() <= reach:
                pa, pb = find(a), find(b)
                parent[max(pa, pb)] = min(pa, pb)
    groups: dict = {}
    for k in range(n):
        groups.setdefault(find(k), []).append(k)
    return list(groups.values())


# Symmetry refinement, as `firmware/src/spacers/symmetry.rs` (`SymmetryConfig::default()`).
SYM_SEARCH_PX = 8
SYM_RADIUS_GAIN = 1.0
SYM_RADIUS_MARGIN_PX = 3.0
SYM_MAX_RADIUS_PX = 32
SYM_COARSE_SPAN = 12
SYM_MIN_RADIUS_PX = 4
SYM_MAX_MOVE_SHARE = 0.3
SYM_MAX_MOVE_MIN_PX = 4.0
SYM_FINE_STEP_PX = 0.25
SYM_FINE_MOVES = 4


def _half_disc(r: int, step: int = 1) -> tuple[np.ndarray, np.ndarray]:
    dy, dx = np.mgrid[0 : r + 1, -r : r + 1]
    keep = ((dy > 0) | (dx > 0)) & (dx * dx + dy * dy <= r * r) & (dy % step == 0) & (dx % step == 0)
    return dx[keep], dy[keep]


def refine_centroid(image: np.ndarray, x: float, y: float, extent_px: float):
    """The centre of point symmetry of `image` (H×W×3 u8) near (x, y): integer pixels within
    `SYM_SEARCH_PX` (the disc's offsets thinned to a lattice of step R / `SYM_COARSE_SPAN`), then bilinear
    quarter pixels with every offset and a parabola per axis; `None` where the minimum is on
    the search square's edge, the disc does not fit, or the minimum is further from the start than
    max(`SYM_MAX_MOVE_MIN_PX`, `SYM_MAX_MOVE_SHARE` × extent) (the firmware's `symmetry::refine`)."""
    h, w = image.shape[:2]
    if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(extent_px)):
        return None
    cx0, cy0 = int(np.floor(x + 0.5)), int(np.floor(y + 0.5))
    if cx0 < 0 or cy0 < 0 or cx0 >= w or cy0 >= h:
        return None
    s = SYM_SEARCH_PX
    room = min(cx0, cy0, w - 1 - cx0, h - 1 - cy0) - s - 2
    wanted = int(np.clip(np.floor(SYM_RADIUS_GAIN * extent_px + SYM_RADIUS_MARGIN_PX + 0.5), 0, SYM_MAX_RADIUS_PX))
    r = min(wanted, room)
    if r < max(1, SYM_MIN_RADIUS_PX):
        return None
    cdx, cdy = _half_disc(r, max(1, r // SYM_COARSE_SPAN))
    # Work on the window every sample lies in (`room` keeps it inside the image), in its coordinates.
    m = r + s + 2
    win = image[cy0 - m : cy0 + m + 1, cx0 - m : cx0 + m + 1]
    ox0, oy0 = cx0 - m, cy0 - m
    cx0, cy0 = m, m
    img = win.astype(np.int64)
    best = None
    for oy in range(-s, s + 1):
        for ox in range(-s, s + 1):
            cx, cy = cx0 + ox, cy0 + oy
            d = img[cy + cdy, cx + cdx] - img[cy - cdy, cx - cdx]
            c = int((d * d).sum())
            if best is None or c < best[0]:
                best = (c, ox, oy)
    _, ox, oy = best
    if abs(ox) == s or abs(oy) == s:
        return None
    dx, dy = _half_disc(r)
    f = win.astype(np.float64)

    def cost(px: float, py: float) -> float:
        x0, y0 = np.floor(px), np.floor(py)
        fx, fy = px - x0, py - y0
        x0, y0 = int(x0), int(y0)
        wts = ((1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy)

        def sample(xs, ys):
            return (wts[0] * f[ys, xs] + wts[1] * f[ys, xs + 1] + wts[2] * f[ys + 1, xs]
                    + wts[3] * f[ys + 1, xs + 1])

        d = sample(x0 + dx, y0 + dy) - sample(x0 - dx, y0 - dy)
        return float((d * d).sum())

    st = SYM_FINE_STEP_PX
    px, py = float(cx0 + ox), float(cy0 + oy)

    def grid(px, py):
        return np.array([[cost(px + (i - 1) * st, py + (j - 1) * st) for i in range(3)] for j in range(3)])

    g = grid(px, py)
    for _ in range(SYM_FINE_MOVES):
        j, i = np.unravel_index(np.argmin(g), g.shape)
        if (i, j) == (1, 1):
            break
        px += (i - 1) * st
        py += (j - 1) * st
        g = grid(px, py)

    def vertex(a, b, c):
        den = a - 2 * b + c
        return float(np.clip(0.5 * (a - c) / den, -0.5, 0.5)) if np.isfinite(den) and den > 0 else 0.0

    rx = ox0 + px + st * vertex(g[1, 0], g[1, 1], g[1, 2])
    ry = oy0 + py + st * vertex(g[0, 1], g[1, 1], g[2, 1])
    # Further from the start than the spacer's size allows: its conductors, not its centre.
    if np.hypot(rx - x, ry - y) > max(SYM_MAX_MOVE_MIN_PX, SYM_MAX_MOVE_SHARE * extent_px):
        return None
    return (rx, ry)


FILTER_MIN_CELLS_CONFIRMED = 1


def detections(classes: np.ndarray, prob: np.ndarray, filter_min_cells: int, filter_radius_px: float,
               min_cells: int = 2, image: np.ndarray | None = None,
               filter_min_cells_confirmed: int = FILTER_MIN_CELLS_CONFIRMED):
    """Detections of one tile: list of dicts with centroid (px), score, cells, kept flag. The
    conductor search disc has radius `filter_radius_px` plus half the mask's larger bounding-box
    side (a spacer clamps its conductors at its ends, so a near spacer's conductors lie far from
    its centroid), as onboard (`firmware/src/spacers`). With `image` (the tile) every kept
    detection's centre is refined by the image's point symmetry (`refine_centroid`), and a detection
    with fewer conductor cells, down to `filter_min_cells_confirmed`, is kept where that refinement
    succeeds (the firmware's `min_conductor_px_confirmed`); `mask_x`, `mask_y` keep the mask centroid."""
    out = []
    cond_r, cond_c = np.nonzero(classes == 1)
    cond_x = cond_c * STRIDE + (STRIDE - 1) / 2
    cond_y = cond_r * STRIDE + (STRIDE - 1) / 2

    def detect(rr, cc):
        wgt = prob[rr, cc].astype(np.float64)
        wgt = np.maximum(wgt, 1.0)
        x = float((wgt * (cc * STRIDE + (STRIDE - 1) / 2)).sum() / wgt.sum())
        y = float((wgt * (rr * STRIDE + (STRIDE - 1) / 2)).sum() / wgt.sum())
        extent = STRIDE * (1 + max(rr.max() - rr.min(), cc.max() - cc.min()))
        radius = filter_radius_px + 0.5 * extent
        n_cond = int((np.hypot(cond_x - x, cond_y - y) <= radius).sum())
        weak = n_cond >= min(filter_min_cells, filter_min_cells_confirmed)
        refined = refine_centroid(image, x, y, extent) if image is not None and weak else None
        kept = n_cond >= filter_min_cells or (weak and refined is not None)
        rx, ry = refined if refined is not None else (x, y)
        return dict(x=rx, y=ry, mask_x=x, mask_y=y, refined=refined is not None,
                    score=float(prob[rr, cc].mean()) / 255.0, rr=rr, cc=cc, extent=extent,
                    n_cond=n_cond, kept=kept)

    comps = components(classes == 2)
    # The module's constants read at call time (`training/postproc_variants.py` sets them).
    for group in merge_groups(comps, MERGE_SHARE, MERGE_MAX_GAP):
        if len(group) > 1:
            # A merge stands only where the image's point symmetry confirms the merged centre.
            rr = np.concatenate([comps[k][0] for k in group])
            cc = np.concatenate([comps[k][1] for k in group])
            if len(rr) >= min_cells:
                d = detect(rr, cc)
                if d["refined"] and d["kept"]:
                    out.append(d)
                    continue
        for k in group:
            rr, cc = comps[k]
            if len(rr) >= min_cells:
                out.append(detect(rr, cc))
    return out


def upsample_logits(logits: np.ndarray) -> np.ndarray:
    """3×h×w logits at stride 2 → 3×2h×2w, bilinear with the cells' centres at their pixels' centre
    (a cell covers pixels 2r, 2r + 1; edges clamped): the full-resolution logits a mask is read from."""
    _, h, w = logits.shape

    def axis(n):
        src = (np.arange(2 * n) + 0.5) / 2 - 0.5
        i0 = np.clip(np.floor(src).astype(int), 0, n - 1)
        i1 = np.clip(i0 + 1, 0, n - 1)
        return i0, i1, np.clip(src - np.floor(src), 0, 1) * (src >= 0)

    y0, y1, fy = axis(h)
    x0, x1, fx = axis(w)
    rows = logits[:, y0, :] * (1 - fy)[None, :, None] + logits[:, y1, :] * fy[None, :, None]
    return rows[:, :, x0] * (1 - fx)[None, None, :] + rows[:, :, x1] * fx[None, None, :]


def spacer_pixels(logits: np.ndarray, offset=None) -> np.ndarray:
    """The full-resolution spacer pixels of one tile's 3×h×w logits: the argmax of `upsample_logits` of
    the logits plus `offset` (3 floats, or None for none) per class."""
    if offset is not None:
        logits = logits + np.asarray(offset, logits.dtype)[:, None, None]
    return upsample_logits(logits).argmax(axis=0) == 2


def instance_mask(d: dict, shape: tuple[int, int], spacer_full: np.ndarray | None) -> np.ndarray:
    """A detection's full-resolution mask (u8, `shape`): its cells blown up to their 2×2 pixels, or,
    with `spacer_full` (the tile's argmax of `upsample_logits` == spacer), the spacer pixels within
    one cell of the detection's cells (a boundary that follows the logits, not the cell grid; the
    cells where none of them is left)."""
    h, w = shape[0] // STRIDE, shape[1] // STRIDE
    block = np.ones((STRIDE, STRIDE), np.uint8)
    m = np.zeros((h, w), np.uint8)
    m[d["rr"], d["cc"]] = 1
    cells = np.kron(m, block)
    if spacer_full is None:
        return cells
    grown = m.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            grown[max(0, dy):h + min(0, dy), max(0, dx):w + min(0, dx)] |= \
                m[max(0, -dy):h - max(0, dy), max(0, -dx):w - max(0, dx)]
    full = (np.kron(grown, block) & spacer_full).astype(np.uint8)
    # A component too thin for its upsampled logits to stay spacer anywhere keeps its cells.
    return full if full.any() else cells


def evaluate(model_path: str, test: dict, filter_min_cells: int = 8, filter_radius_px: float = 48.0,
             match_px: float = 8.0, min_visible_px: int = 40, min_visibility: float = 0.9,
             threads: int = 2, masks: str = "bilinear", mask_logit_offset=None) -> dict:
    """Metrics of one ONNX model on a test split. A spacer counts for recall and centroid error
    when at least `min_visibility` of its pixels are visible in the tile and it covers at least
    `min_visible_px` pixels: a spacer cut by the tile border is whole in the overlapping tile
    onboard, and the centroid of a cut mask is not its projected centre. `masks`: the instance masks
    scored for AP, "bilinear" (`instance_mask` on the upsampled logits) or "cells" (2×2 blocks);
    `mask_logit_offset` (3 floats, the model's `metrics.json` `model.mask_logit_offset`, from a training
    with the full-resolution mask loss) is added to the logits before they are upsampled."""
    sess = session(model_path, threads)
    images = test["images"]
    n, h, w = test["classes"].shape
    logits = run_logits(sess, images)
    classes, prob = decode(logits)
    # Conductor IoU at cell level.
    lab = cell_labels(test["classes"], STRIDE)
    inter = np.logical_and(classes == 1, lab == 1).sum()
    union = np.logical_or(classes == 1, lab == 1).sum()
    spacer_iou = np.logical_and(classes == 2, lab == 2).sum() / max(1, np.logical_or(classes == 2, lab == 2).sum())
    # COCO ground truth and results.
    gt = dict(images=[], annotations=[], categories=[{"id": 1, "name": "spacer"}])
    res = []
    errs, errs_mask, n_vis, n_hit, n_fp_kept, n_fp_raw = [], [], 0, 0, 0, 0
    centres = test["centres"]
    visibility = test.get("visibility", np.ones(len(centres)))
    ann_id = 1
    for i in range(n):
        gt["images"].append({"id": i, "width": int(w), "height": int(h)})
        inst = test["instances"][i]
        gts = []
        for k in np.unique(inst):
            if k == 0:
                continue
            m = np.asfortranarray((inst == k).astype(np.uint8))
            area = int(m.sum())
            rle = mask_util.encode(m)
            rle["counts"] = rle["counts"].decode()
            gt["annotations"].append({"id": ann_id, "image_id": i, "category_id": 1, "segmentation": rle,
                                      "area": area, "bbox": list(mask_util.toBbox(rle)), "iscrowd": 0})
            ann_id += 1
            at = (centres[:, 0] == i) & (centres[:, 3] == k)
            sel = centres[at & (visibility >= min_visibility)]
            if len(sel) and area >= min_visible_px:
                gts.append((sel[0, 1], sel[0, 2]))
        dets = detections(classes[i], prob[i], filter_min_cells, filter_radius_px, image=images[i])
        spacer_full = spacer_pixels(logits[i], mask_logit_offset) if masks == "bilinear" else None
        for d in dets:
            full = np.asfortranarray(instance_mask(d, (h, w), spacer_full))
            rle = mask_util.encode(full)
            rle["counts"] = rle["counts"].decode()
            res.append({"image_id": i, "category_id": 1, "segmentation": rle, "score": d["score"]})
        kept = [d for d in dets if d["kept"]]
        used = set()
        for gx, gy in gts:
            n_vis += 1
            best, bd = None, match_px
            for j, d in enumerate(kept):
                dd = np.hypot(d["x"] - gx, d["y"] - gy)
                if j not in used and dd <= bd:
                    best, bd = j, dd
            if best is not None:
                used.add(best)
                n_hit += 1
                errs.append(bd)
                errs_mask.append(np.hypot(kept[best]["mask_x"] - gx, kept[best]["mask_y"] - gy))
        # A kept detection that matches no visible spacer and overlaps no (cut) spacer is false.
        for j, d in enumerate(kept):
            if j in used:
                continue
            if not np.any(inst[d["rr"] * STRIDE, d["cc"] * STRIDE]):
                n_fp_kept += 1
        n_fp_raw += sum(1 for d in dets if not np.any(inst[d["rr"] * STRIDE, d["cc"] * STRIDE]))
    coco_gt = COCO()
    coco_gt.dataset = gt
    coco_gt.createIndex()
    stats = [0.0] * 12
    if res:
        coco_dt = coco_gt.loadRes(res)
        ev = COCOeval(coco_gt, coco_dt, "segm")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
        stats = [float(s) for s in ev.stats]
    errs = np.array(errs) if errs else np.array([np.nan])
    errs_mask = np.array(errs_mask) if errs_mask else np.array([np.nan])
    return dict(
        AP=100 * stats[0], AP50=100 * stats[1], AP75=100 * stats[2], APs=100 * stats[3], APm=100 * stats[4],
        conductor_iou=float(inter / max(1, union)), spacer_cell_iou=float(spacer_iou),
        centroid_err_median_px=float(np.nanmedian(errs)), centroid_err_p95_px=float(np.nanpercentile(errs, 95)),
        centroid_err_mask_median_px=float(np.nanmedian(errs_mask)),
        centroid_err_mask_p95_px=float(np.nanpercentile(errs_mask, 95)),
        recall=n_hit / max(1, n_vis), visible_spacers=n_vis,
        false_per_tile_filtered=n_fp_kept / n, false_per_tile_raw=n_fp_raw / n, tiles=n,
        filter=(f">= {filter_min_cells} conductor cells within {filter_radius_px} px + half the mask extent "
                f"(>= {FILTER_MIN_CELLS_CONFIRMED} where the symmetry refinement succeeds)"),
        visible=f"visibility >= {min_visibility} and >= {min_visible_px} px",
    ), classes
