"""Evaluation of an ONNX segmenter on the held-out tiles, with pycocotools.

Post-processing mirrors the onboard pipeline (firmware, `ExtractConfig::default()`): argmax
classes and P(spacer) at stride 2 → 8-connected components of the spacer class (≥ 2 cells =
8 px) → centroid weighted by P(spacer) over the component → false-detection filter "at least
`filter_min_cells` conductor cells (8 = 32 px) within `filter_radius_px` (48 px) plus half the
mask's larger bounding-box side of the centroid" → detections. Not mirrored: the onboard split
of touching instances (rare on single tiles).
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


def session(path: str, threads: int = 2) -> ort.InferenceSession:
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    return ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])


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


def detections(classes: np.ndarray, prob: np.ndarray, filter_min_cells: int, filter_radius_px: float,
               min_cells: int = 2):
    """Detections of one tile: list of dicts with centroid (px), score, cells, kept flag. The
    conductor search disc has radius `filter_radius_px` plus half the mask's larger bounding-box
    side (a spacer clamps its conductors at its ends, so a near spacer's conductors lie far from
    its centroid), as onboard (`firmware/src/spacers`)."""
    out = []
    h, w = classes.shape
    cond_r, cond_c = np.nonzero(classes == 1)
    cond_x = cond_c * STRIDE + (STRIDE - 1) / 2
    cond_y = cond_r * STRIDE + (STRIDE - 1) / 2
    for rr, cc in components(classes == 2):
        if len(rr) < min_cells:
            continue
        wgt = prob[rr, cc].astype(np.float64)
        wgt = np.maximum(wgt, 1.0)
        x = float((wgt * (cc * STRIDE + (STRIDE - 1) / 2)).sum() / wgt.sum())
        y = float((wgt * (rr * STRIDE + (STRIDE - 1) / 2)).sum() / wgt.sum())
        extent = STRIDE * (1 + max(rr.max() - rr.min(), cc.max() - cc.min()))
        radius = filter_radius_px + 0.5 * extent
        n_cond = int((np.hypot(cond_x - x, cond_y - y) <= radius).sum())
        out.append(dict(x=x, y=y, score=float(prob[rr, cc].mean()) / 255.0, rr=rr, cc=cc,
                        n_cond=n_cond, kept=n_cond >= filter_min_cells))
    return out


def evaluate(model_path: str, test: dict, filter_min_cells: int = 8, filter_radius_px: float = 48.0,
             match_px: float = 8.0, min_visible_px: int = 40, min_visibility: float = 0.9,
             threads: int = 2) -> dict:
    """Metrics of one ONNX model on a test split. A spacer counts for recall and centroid error
    when at least `min_visibility` of its pixels are visible in the tile and it covers at least
    `min_visible_px` pixels: a spacer cut by the tile border is whole in the overlapping tile
    onboard, and the centroid of a cut mask is not its projected centre."""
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
    errs, n_vis, n_hit, n_fp_kept, n_fp_raw = [], 0, 0, 0, 0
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
        dets = detections(classes[i], prob[i], filter_min_cells, filter_radius_px)
        for d in dets:
            m = np.zeros((h // STRIDE, w // STRIDE), np.uint8)
            m[d["rr"], d["cc"]] = 1
            full = np.asfortranarray(np.kron(m, np.ones((STRIDE, STRIDE), np.uint8)))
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
    return dict(
        AP=100 * stats[0], AP50=100 * stats[1], AP75=100 * stats[2], APs=100 * stats[3], APm=100 * stats[4],
        conductor_iou=float(inter / max(1, union)), spacer_cell_iou=float(spacer_iou),
        centroid_err_median_px=float(np.nanmedian(errs)), centroid_err_p95_px=float(np.nanpercentile(errs, 95)),
        recall=n_hit / max(1, n_vis), visible_spacers=n_vis,
        false_per_tile_filtered=n_fp_kept / n, false_per_tile_raw=n_fp_raw / n, tiles=n,
        filter=f">= {filter_min_cells} conductor cells within {filter_radius_px} px + half the mask extent",
        visible=f"visibility >= {min_visibility} and >= {min_visible_px} px",
    ), classes
