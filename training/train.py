#!/usr/bin/env python3
"""One command: dataset → train → ONNX → static int8 → evaluate → fixtures → model card.

    training/.venv/bin/python training/train.py --total-minutes 84   # full run, whole command ≤ 84 min
    training/.venv/bin/python training/train.py --quick    # smoke run (a few minutes)

Outputs (in --models, default `models/`): spacer-seg-fp32.onnx, spacer-seg-int8.onnx,
metrics.json, fixtures/ (tiles + onnxruntime argmax for the tract test), README.md.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from sagseg.data import build_datasets, load_npz, soft_targets  # noqa: E402
from sagseg.evaluate import evaluate, run_logits, session  # noqa: E402
from sagseg.model import OUTPUT_STRIDE, SagSeg, count_params, export_onnx, macs_per_input_pixel  # noqa: E402
from sagseg.modelcard import write_model_card  # noqa: E402
from sagseg.quantize import depthwise_convs, head_conv, quantize  # noqa: E402

CLASS_WEIGHTS = torch.tensor([1.0, 2.0, 3.0])
SPACER_CROP_P = 0.7
PHOTOMETRIC_KEEP = 0.2
# int8 calibration tiles (MinMax): 256 lose 0.6 AP points against fp32, 64 lost 1.0.
CALIB_TILES = 256
POST_MINUTES = 9.0


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def photometric(x: torch.Tensor, g: torch.Generator) -> torch.Tensor:
    """Per-crop colour and contrast randomisation (labels unchanged), so the net keys on shape rather
    than on the training land covers' colours (the held-out covers — bright snow, grey gravel — are
    never seen in training): channel gains, a grey version, contrast about the crop mean, brightness,
    gamma and polarity inversion (dark wires on a bright ground). A share PHOTOMETRIC_KEEP of the
    crops is left as rendered."""
    n = x.shape[0]

    def r(*shape):
        return torch.rand(*shape, generator=g)

    keep = r(n, 1, 1, 1) < PHOTOMETRIC_KEEP
    y = x * (0.7 + 0.6 * r(n, 3, 1, 1))
    y = torch.where(r(n, 1, 1, 1) < 0.25, y.mean(1, keepdim=True).expand_as(y), y)
    mean = y.mean((1, 2, 3), keepdim=True)
    contrast = torch.exp((r(n, 1, 1, 1) - 0.6) * 1.6)
    y = ((y - mean) * contrast + mean + (r(n, 1, 1, 1) - 0.4) * 0.6).clamp(0.0, 1.0)
    y = y.clamp_min(1e-4) ** torch.exp((r(n, 1, 1, 1) - 0.5) * 0.8)
    y = torch.where(r(n, 1, 1, 1) < 0.2, 1.0 - y, y)
    return torch.where(keep, x, y).contiguous()


def augment(x: torch.Tensor, y: torch.Tensor, g: torch.Generator, w: torch.Tensor | None = None,
            labels: torch.Tensor | None = None):
    """Random 90° rotations and flips (label preserving), applied per batch to the crops, their
    targets, their cell weights and their full-resolution labels alike."""
    k = int(torch.randint(0, 4, (1,), generator=g))
    flip = bool(int(torch.randint(0, 2, (1,), generator=g)))

    def t(a):
        if a is None:
            return None
        a = torch.rot90(a, k, (2, 3))
        return a.flip(3) if flip else a

    return t(x), t(y), t(w), t(labels)


def crops(images, targets, centres_by_tile, idx, crop: int, g: torch.Generator, weights=None, classes=None):
    """crop×crop windows at even offsets (so the stride-2 targets stay aligned; the net sees
    every even phase of its 16-px grid, as tiles at even origins do onboard);
    a fraction SPACER_CROP_P of them centred near a spacer when the tile has one (spacer pixels
    are rare: ≈ 1.4 % of the sim's tile pixels). With `classes` (N×H×W u8) the crops' full-resolution
    class labels come back too (N×1×crop×crop, int64), else None."""
    n, h, w, _ = images.shape
    xs, ys, ws, ls = [], [], [], []
    for i in idx.tolist():
        cs = centres_by_tile.get(i)
        if cs and float(torch.rand(1, generator=g)) < SPACER_CROP_P:
            cx, cy = cs[int(torch.randint(0, len(cs), (1,), generator=g))]
            jx, jy = (torch.rand(2, generator=g) - 0.5) * crop * 0.6
            x0, y0 = int(cx + jx) - crop // 2, int(cy + jy) - crop // 2
        else:
            x0 = int(torch.randint(0, w - crop + 1, (1,), generator=g))
            y0 = int(torch.randint(0, h - crop + 1, (1,), generator=g))
        x0 = min(max(0, x0 // 2 * 2), w - crop)
        y0 = min(max(0, y0 // 2 * 2), h - crop)
        xs.append(images[i, y0 : y0 + crop, x0 : x0 + crop])
        ys.append(targets[i, :, y0 // 2 : (y0 + crop) // 2, x0 // 2 : (x0 + crop) // 2])
        if weights is not None:
            ws.append(weights[i, :, y0 // 2 : (y0 + crop) // 2, x0 // 2 : (x0 + crop) // 2])
        if classes is not None:
            ls.append(classes[i, y0 : y0 + crop, x0 : x0 + crop])
    x = torch.stack(xs).permute(0, 3, 1, 2).float().div_(255.0)
    labels = torch.stack(ls)[:, None].long() if ls else None
    return x, torch.stack(ys), (torch.stack(ws).float() if ws else None), labels


def instance_weights(instances: np.ndarray, ref_area_px: float, max_weight: float, stride: int = 2) -> np.ndarray:
    """Per output cell loss weights that give small spacers a voice: a cell holding a pixel of a
    spacer of `area` pixels weighs clamp(sqrt(ref_area_px / area), 1, max_weight), every other cell 1
    (the largest weight of the cell's pixels). Without them a 150 px far spacer is a rounding error
    beside an 8000 px near one, in the cross-entropy and in the Dice alike. N×1×(H/s)×(W/s) float16."""
    n, h, w = instances.shape
    out = np.ones((n, 1, h // stride, w // stride), np.float16)
    for i in range(n):
        inst = instances[i]
        if not inst.any():
            continue
        area = np.bincount(inst.ravel()).astype(np.float32)
        wk = np.clip(np.sqrt(ref_area_px / np.maximum(area, 1.0)), 1.0, max_weight)
        wk[0] = 1.0
        px = wk[inst]
        out[i, 0] = px.reshape(h // stride, stride, w // stride, stride).max(axis=(1, 3))
    return out


# The model-info keys that describe how the weights were trained, not the architecture: kept in
# DATA/training.json so that `--export-only` records them from there.
TRAINED_WITH = ("balance_area_px", "balance_max", "fullres_weight", "mask_logit_offset")


def mask_logit_offset() -> list[float]:
    """What the full-resolution masks are read from: logits + this offset (−log of the class weights)
    are the per-cell class area fractions' log-odds, since the class-weighted soft cross-entropy's
    optimum is softmax(logits) ∝ weight × fraction. Stored in the metrics (`model.mask_logit_offset`)
    for `evaluate`."""
    return [-math.log(float(c)) for c in CLASS_WEIGHTS]


def loss_fn(logits: torch.Tensor, target: torch.Tensor, cell_w: torch.Tensor | None = None,
            labels: torch.Tensor | None = None, fullres_weight: float = 0.0) -> torch.Tensor:
    """Class-weighted soft cross-entropy + soft Dice on the spacer channel; `cell_w` (N×1×h×w, from
    `instance_weights`) weighs both per output cell. With `fullres_weight` > 0 and the crops'
    full-resolution `labels` (N×1×H×W), plus that times the cross-entropy of the bilinearly upsampled
    (align_corners=False, as `evaluate.upsample_logits`) offset logits (`mask_logit_offset`: the
    fractions' log-odds, so this term and the class weights ask the same of each cell) against the
    pixels' classes, each pixel weighed by its cell's `cell_w`: it trains the boundary the AP masks
    are read from, inside the cells."""
    logp = F.log_softmax(logits, dim=1)
    w = CLASS_WEIGHTS.view(1, 3, 1, 1)
    cw = torch.ones_like(logits[:, :1]) if cell_w is None else cell_w
    ce = -(cw * w * target * logp).sum() / (cw * w * target).sum()
    p = logp.exp()[:, 2:3]
    t = target[:, 2:3]
    dice = 1 - (2 * (cw * p * t).sum() + 1) / ((cw * p).sum() + (cw * t).sum() + 1)
    loss = ce + 0.5 * dice
    if fullres_weight > 0 and labels is not None:
        offset = torch.tensor(mask_logit_offset()).view(1, 3, 1, 1)
        up = F.interpolate(logits + offset, scale_factor=OUTPUT_STRIDE, mode="bilinear", align_corners=False)
        nll = -F.log_softmax(up, dim=1).gather(1, labels)
        pw = F.interpolate(cw, scale_factor=OUTPUT_STRIDE, mode="nearest")
        loss = loss + fullres_weight * (pw * nll).sum() / pw.sum()
    return loss


def train(model, train_set: dict, minutes: float, max_epochs: int, batch: int, seed: int, log, crop: int,
          max_lr: float = 4e-3, balance_area_px: float = 0.0, balance_max: float = 4.0,
          fullres_weight: float = 0.0):
    torch.manual_seed(seed)
    g = torch.Generator().manual_seed(seed)
    images = torch.from_numpy(train_set["images"])  # N H W 3 u8
    centres_by_tile: dict = {}
    for t, cx, cy, _ in train_set["centres"]:
        centres_by_tile.setdefault(int(t), []).append((cx, cy))
    targets = torch.from_numpy(soft_targets(train_set["classes"]))
    weights = None
    if balance_area_px > 0:
        weights = torch.from_numpy(instance_weights(train_set["instances"], balance_area_px, balance_max))
        log(f"instance-balanced loss: weight sqrt({balance_area_px:.0f} px / area) in [1, {balance_max:g}]")
    classes = torch.from_numpy(train_set["classes"]) if fullres_weight > 0 else None
    if classes is not None:
        log(f"full-resolution mask loss, weight {fullres_weight:g}")
    n = len(images)
    steps_per_epoch = n // batch
    total_steps = steps_per_epoch * max_epochs
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3, weight_decay=1e-4)
    model = model.to(memory_format=torch.channels_last)
    model.train()
    t0 = time.time()
    step = 0
    budget_s = minutes * 60
    for epoch in range(max_epochs):
        perm = torch.randperm(n, generator=g)
        run = 0.0
        for b in range(steps_per_epoch):
            idx = perm[b * batch : (b + 1) * batch]
            x, y, w, lab = crops(images, targets, centres_by_tile, idx, crop, g, weights, classes)
            x, y, w, lab = augment(photometric(x, g), y, g, w, lab)
            x = x.contiguous(memory_format=torch.channels_last)
            loss = loss_fn(model(x), y, w, lab, fullres_weight)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            # One-cycle on progress = max(step fraction, time fraction): warm-up 5 %, cosine
            # down to 2 % of the peak, so a run cut by the time budget still ends annealed.
            progress = max(step / total_steps, (time.time() - t0) / budget_s)
            lr = max_lr * (progress / 0.05 if progress < 0.05 else
                           0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * min(1.0, (progress - 0.05) / 0.95))))
            for group in opt.param_groups:
                group["lr"] = lr
            opt.step()
            step += 1
            run += float(loss.detach())
            if step % 500 == 0:
                log(f"step {step} epoch {epoch} lr {lr:.2e} loss {run / (b + 1):.4f} "
                    f"({time.time() - t0:.0f} s, {step * batch / (time.time() - t0):.1f} crops/s)")
            if time.time() - t0 > budget_s:
                log(f"time budget reached at epoch {epoch} step {b}")
                return dict(epochs=epoch + b / steps_per_epoch, steps=step, seconds=time.time() - t0)
        log(f"epoch {epoch + 1}/{max_epochs} loss {run / steps_per_epoch:.4f} "
            f"({time.time() - t0:.0f} s, {step * batch / (time.time() - t0):.1f} img/s)")
    return dict(epochs=max_epochs, steps=step, seconds=time.time() - t0)


def write_fixtures(fixdir: Path, test: dict, int8_path: Path, fp32_path: Path, count: int) -> dict:
    """Test tiles as PNG plus onnxruntime's argmax (raw u8, row-major) for the tract test."""
    fixdir.mkdir(parents=True, exist_ok=True)
    # Prefer tiles with spacers in them.
    has = [i for i in range(len(test["images"])) if (test["classes"][i] == 2).any()]
    pick = (has + [i for i in range(len(test["images"])) if i not in has])[:count]
    s8, s32 = session(str(int8_path), 1), session(str(fp32_path), 1)
    entries = []
    for j, i in enumerate(pick):
        img = test["images"][i]
        name = f"tile{j:02d}"
        Image.fromarray(img).save(fixdir / f"{name}.png", optimize=True)
        for tag, s in (("int8", s8), ("fp32", s32)):
            lg = run_logits(s, img[None])[0]
            (fixdir / f"{name}.{tag}.argmax.u8").write_bytes(lg.argmax(0).astype(np.uint8).tobytes())
        entries.append(dict(name=name, width_px=int(img.shape[1]), height_px=int(img.shape[0]),
                            out_width=int(lg.shape[2]), out_height=int(lg.shape[1])))
    manifest = dict(
        tiles=entries,
        normalisation="float32 NCHW RGB = u8 / 255",
        argmax="onnxruntime CPU, row-major u8, [out_height][out_width], classes 0 bg 1 conductor 2 spacer",
        int8_sha256=sha256(int8_path),
        fp32_sha256=sha256(fp32_path),
    )
    (fixdir / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest


def write_frame_fixture(fixdir: Path, test: dict, cols: int = 8, rows: int = 4) -> dict:
    """A mosaic of held-out tiles with spacers, as a small 'frame' for the Rust detection test,
    with the centres of the spacers that lie wholly inside their tile."""
    has = [i for i in range(len(test["images"])) if (test["classes"][i] == 2).any()]
    pick = has[-cols * rows :]
    t = test["images"].shape[1]
    frame = np.zeros((rows * t, cols * t, 3), np.uint8)
    truth = []
    for k, i in enumerate(pick):
        r, c = divmod(k, cols)
        frame[r * t : (r + 1) * t, c * t : (c + 1) * t] = test["images"][i]
        inst = test["instances"][i]
        for ti, x, y, kk in test["centres"][test["centres"][:, 0] == i]:
            m = inst == int(kk)
            vis = test["visibility"][(test["centres"][:, 0] == i) & (test["centres"][:, 3] == kk)]
            if m.sum() < 40 or (len(vis) and vis[0] < 0.9) or m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any():
                continue
            truth.append(dict(x_px=float(x + c * t), y_px=float(y + r * t)))
    Image.fromarray(frame).save(fixdir / "frame00.png", optimize=True)
    spec = dict(width_px=cols * t, height_px=rows * t, spacers=truth,
                note="mosaic of held-out test tiles; spacers wholly inside their tile")
    (fixdir / "frame00.truth.json").write_text(json.dumps(spec, indent=1) + "\n")
    return spec


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="smoke run: tiny data, one short epoch")
    ap.add_argument("--data", type=Path, default=HERE / "data")
    ap.add_argument("--models", type=Path, default=HERE.parent / "models")
    ap.add_argument("--reuse-data", action="store_true", help="keep existing DATA/{train,test}.npz")
    ap.add_argument("--n-train", type=int, default=10000)
    ap.add_argument("--n-test", type=int, default=600)
    ap.add_argument("--tile", type=int, default=256)
    ap.add_argument("--seed-train", type=int, default=20230510)
    ap.add_argument("--seed-test", type=int, default=77000001)
    ap.add_argument("--epochs", type=int, default=30,
                    help="epochs (the LR schedule runs over them, or over the time budget if that ends first)")
    ap.add_argument("--minutes", type=float, default=38.0, help="training time budget")
    ap.add_argument("--total-minutes", type=float,
                    help="budget of the whole command: training gets what is left after the data, "
                         "minus POST_MINUTES for export, quantization, evaluation and the model card")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--crop", type=int, default=128, help="training crop (multiple of 16)")
    ap.add_argument("--resume", type=Path, help="start from this state dict (fine-tuning)")
    ap.add_argument("--export-only", action="store_true",
                    help="no training: export, quantize, evaluate the --resume weights "
                         "(training record from DATA/training.json)")
    ap.add_argument("--channels", type=lambda v: [int(c) for c in v.split(",")], default=[32, 64, 96],
                    help="widths at 1/4, 1/8 and 1/16 resolution (shipped since session 14: 32,64,96; "
                         "before: 32,48,64)")
    ap.add_argument("--half-res", type=int, default=0, metavar="C2",
                    help="width of the 1/2-resolution stem branch and head (0: patchify stem, head at 1/4)")
    ap.add_argument("--lr", type=float, default=4e-3, help="peak learning rate")
    ap.add_argument("--balance-area", type=float, default=1600.0, metavar="PX",
                    help="instance-balanced loss: cells of a spacer of area A px weigh sqrt(PX / A), "
                         "clamped to [1, --balance-max] (0: off, as before session 14)")
    ap.add_argument("--balance-max", type=float, default=4.0)
    ap.add_argument("--fullres-weight", type=float, default=0.0,
                    help="weight of the full-resolution mask loss (loss_fn; 0: off, as before session 19)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--no-textures", action="store_true",
                    help="no photo-textured land cover in the training split (training/textures.py)")
    args = ap.parse_args()
    if args.quick:
        args.n_train, args.n_test, args.epochs, args.minutes = 96, 32, 1, 2.0
        args.data = args.data / "quick"
    torch.set_num_threads(args.threads)
    args.models.mkdir(parents=True, exist_ok=True)
    args.data.mkdir(parents=True, exist_ok=True)
    logf = open(args.data / "train.log", "a")

    def log(msg):
        print(msg, flush=True)
        logf.write(msg + "\n")
        logf.flush()

    t_start = time.time()
    command = "training/.venv/bin/python training/train.py " + " ".join(sys.argv[1:])
    textures, texture_names = None, []
    if not args.no_textures:
        from textures import extract

        textures = args.data / "textures"
        texture_names = sorted(m["name"] for m in extract(textures))
        log(f"photo textures: {', '.join(texture_names)} in {textures}")
    if not (args.reuse_data and (args.data / "train.npz").exists()):
        src = build_datasets(args.data, HERE.parent, args.n_train, args.n_test, args.tile,
                             args.seed_train, args.seed_test, textures)
        (args.data / "source.txt").write_text(src)
    src = (args.data / "source.txt").read_text().strip()
    train_set, test_set = load_npz(args.data / "train.npz"), load_npz(args.data / "test.npz")
    log(f"data: {src}, train {len(train_set['images'])}, test {len(test_set['images'])} "
        f"({time.time() - t_start:.0f} s)")

    model = SagSeg(*args.channels, c2=args.half_res)
    if args.resume:
        model.load_state_dict(torch.load(args.resume))
        log(f"resumed from {args.resume}")
    info = dict(params=count_params(model), macs_per_px=macs_per_input_pixel(model), channels=args.channels,
                half_res=args.half_res, balance_area_px=args.balance_area, balance_max=args.balance_max,
                fullres_weight=args.fullres_weight,
                mask_logit_offset=mask_logit_offset() if args.fullres_weight > 0 else None)
    log(f"model: {info}")
    if args.total_minutes:
        args.minutes = args.total_minutes - (time.time() - t_start) / 60 - POST_MINUTES
        log(f"training budget {args.minutes:.1f} min")
    if args.export_only:
        tr = json.loads((args.data / "training.json").read_text())
        # The loss settings are the ones the weights were trained with (recorded since session 20), not
        # this command line's: a λ > 0 model keeps its mask_logit_offset without --fullres-weight again.
        recorded = {k: v for k, v in tr.get("model", {}).items() if k in TRAINED_WITH}
        if recorded:
            info.update(recorded)
            log(f"loss settings of the weights (training.json): {recorded}")
    else:
        tr = train(model, train_set, args.minutes, args.epochs, args.batch, args.seed_train, log, args.crop,
                   args.lr, args.balance_area, args.balance_max, args.fullres_weight)
        if args.resume and (args.data / "training.json").exists():
            prev = json.loads((args.data / "training.json").read_text())
            tr = dict(steps=prev["steps"] + tr["steps"], seconds=prev["seconds"] + tr["seconds"],
                      epochs=prev["epochs"] + tr["epochs"],
                      stages=prev.get("stages", [prev]) + [dict(tr, lr=args.lr, resumed=str(args.resume))])
        tr["command"] = command
        tr["threads"] = args.threads
        tr["model"] = {k: info[k] for k in TRAINED_WITH}
        (args.data / "training.json").write_text(json.dumps(tr, indent=2) + "\n")
    model.eval()
    model = model.to(memory_format=torch.contiguous_format)
    torch.save(model.state_dict(), args.data / "sagseg.pt")

    out = args.models if not args.quick else args.data
    out.mkdir(parents=True, exist_ok=True)
    fp32 = out / "spacer-seg-fp32.onnx"
    int8 = out / "spacer-seg-int8.onnx"
    export_onnx(model, str(fp32), args.tile)
    calib_idx = np.random.default_rng(1).choice(len(train_set["images"]), min(CALIB_TILES, len(train_set["images"])), False)
    calib = [train_set["images"][i].transpose(2, 0, 1).astype(np.float32) / 255.0 for i in calib_idx]
    # Per-tensor weights on the equalized export (see model.equalize_channels): without the
    # equalization they cost 12 AP points; per-channel weights cost as little but run slower in tract
    # and agree less with onnxruntime (98.8 % of the cells). Depthwise convs and the head stay float.
    qinfo = quantize(str(fp32), str(int8), calib,
                     exclude=head_conv(str(fp32)) + depthwise_convs(str(fp32)))
    qinfo["calibration_tiles"] = len(calib)
    log(f"quantized: {qinfo}")

    m32, _ = evaluate(str(fp32), test_set, mask_logit_offset=info["mask_logit_offset"])
    m8, _ = evaluate(str(int8), test_set, mask_logit_offset=info["mask_logit_offset"])
    log(f"fp32: {m32}")
    log(f"int8: {m8}")
    manifest = write_fixtures(out / "fixtures", test_set, int8, fp32, 4 if not args.quick else 2)
    write_frame_fixture(out / "fixtures", test_set)
    metrics = dict(
        source=src, model=info, training=tr, quantization=qinfo, fp32=m32, int8=m8,
        data=dict(n_train=len(train_set["images"]), n_test=len(test_set["images"]), tile=args.tile,
                  seed_train=args.seed_train, seed_test=args.seed_test,
                  textures=("used in the training split (scikit-image samples: "
                            + ", ".join(texture_names) + ")"
                            if texture_names and "textures" in src else "not used")),
        sha256=dict(int8=manifest["int8_sha256"], fp32=manifest["fp32_sha256"]),
        torch=torch.__version__, total_seconds=time.time() - t_start,
        # An --export-only run keeps the command that trained the weights.
        command=tr.get("command", command),
    )
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    write_model_card(out, metrics)
    log(f"done in {time.time() - t_start:.0f} s → {out}")


if __name__ == "__main__":
    main()
