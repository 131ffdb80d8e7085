#!/usr/bin/env python3
"""Quantization forms side by side, for finding tract's fast int8 path.

Exports the SagSeg net (trained weights from --weights, or random ones) in several int8 forms
plus fp32, and the same for a wider net (random weights: speed only), into --out:

    training/.venv/bin/python training/int8_variants.py --weights training/data/sagseg.pt \
        --out training/data/variants
    SAGSEG_BENCH_VARIANTS=training/data/variants cargo bench -p sagscope-firmware --bench segment

Also writes `agreement.json`: per variant, onnxruntime argmax agreement with its own fp32 on
calibration-disjoint training tiles, and onnxruntime's 1-thread time per 256² tile.

`shipped` is the form `train.py` ships (`sagseg.quantize.quantize`: s8 asymmetric activations, s8
symmetric weights per tensor, depthwise convs and head in float); the others are the forms of the
session-10 search (u8 activations saturate in onnxruntime's AVX2 kernel: `sagseg/quantize.py`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from sagseg.data import load_npz  # noqa: E402
from sagseg.evaluate import run_logits, session  # noqa: E402
from sagseg.model import SagSeg, export_onnx  # noqa: E402
from sagseg.quantize import TileReader, depthwise_convs, head_conv, quantize  # noqa: E402


def variants(fp32: Path):
    dw = depthwise_convs(str(fp32))
    yield "shipped", None
    base = dict(per_channel=False, activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                exclude=[], act_sym=False)
    yield "u8s8_pt", base
    yield "u8s8_pc", {**base, "per_channel": True}
    yield "u8u8_pt", {**base, "weight_type": QuantType.QUInt8}
    yield "s8s8_pt", {**base, "activation_type": QuantType.QInt8, "act_sym": True}
    yield "u8s8_pt_nodw", {**base, "exclude": dw}
    yield "s8s8_pt_nodw", {**base, "activation_type": QuantType.QInt8, "act_sym": True, "exclude": dw}
    yield "s8s8_pc_nodw", {**base, "activation_type": QuantType.QInt8, "act_sym": True, "exclude": dw,
                           "per_channel": True}
    yield "u8u8_pt_nodw", {**base, "weight_type": QuantType.QUInt8, "exclude": dw}


def quantize_variant(fp32: Path, out: Path, calib, s: dict | None) -> None:
    if s is None:
        quantize(str(fp32), str(out), calib, exclude=head_conv(str(fp32)) + depthwise_convs(str(fp32)))
        return
    quantize_static(
        str(fp32), str(out), TileReader(calib),
        quant_format=QuantFormat.QOperator,
        op_types_to_quantize=["Conv", "Relu"],
        per_channel=s["per_channel"],
        activation_type=s["activation_type"],
        weight_type=s["weight_type"],
        nodes_to_exclude=s["exclude"],
        calibrate_method=CalibrationMethod.MinMax,
        extra_options={"ActivationSymmetric": s["act_sym"], "WeightSymmetric": True},
    )


def ort_ms(path: Path, tile: np.ndarray, runs: int = 5) -> float:
    s = session(str(path), 1)
    run_logits(s, tile[None])
    ts = []
    for _ in range(runs):
        t = time.perf_counter()
        run_logits(s, tile[None])
        ts.append((time.perf_counter() - t) * 1e3)
    return float(np.median(ts))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", type=Path, help="state dict of a trained SagSeg (default: random)")
    ap.add_argument("--data", type=Path, default=HERE / "data" / "train.npz", help="tiles for calibration")
    ap.add_argument("--out", type=Path, default=HERE / "data" / "variants")
    ap.add_argument("--channels", type=lambda v: [int(c) for c in v.split(",")], default=[32, 64, 96],
                    help="widths of the --weights net at 1/4, 1/8 and 1/16 resolution (as train.py)")
    ap.add_argument("--wide", action="store_true", help="also a wider net (64/96/128 ch, random weights)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    d = load_npz(args.data)
    imgs = d["images"]
    rng = np.random.default_rng(3)
    pick = rng.choice(len(imgs), min(96, len(imgs)), replace=False)
    calib = [imgs[i].transpose(2, 0, 1).astype(np.float32) / 255.0 for i in pick[:32]]
    evalset = imgs[pick[32:]]
    nets = [("base", SagSeg(*args.channels))]
    if args.weights:
        nets[0][1].load_state_dict(torch.load(args.weights))
    if args.wide:
        nets.append(("wide", SagSeg(64, 96, 128)))
    report = {}
    for tag, net in nets:
        net.eval()
        if tag == "wide" or not args.weights:
            # Random weights: run a few batches in train mode so the BN statistics are sane.
            net.train()
            with torch.no_grad():
                for i in range(0, 64, 16):
                    net(torch.from_numpy(evalset[i % len(evalset): i % len(evalset) + 16]).permute(0, 3, 1, 2).float() / 255)
            net.eval()
        fp32 = args.out / f"{tag}-fp32.onnx"
        export_onnx(net, str(fp32), 256)
        ref = run_logits(session(str(fp32), 1), evalset).argmax(1)
        report[f"{tag}-fp32"] = dict(ort_ms=ort_ms(fp32, evalset[0]))
        for name, s in variants(fp32):
            if tag == "wide" and name not in ("shipped", "u8s8_pt", "s8s8_pt_nodw", "u8s8_pt_nodw"):
                continue
            q = args.out / f"{tag}-{name}.onnx"
            quantize_variant(fp32, q, calib, s)
            lab = run_logits(session(str(q), 1), evalset).argmax(1)
            report[f"{tag}-{name}"] = dict(agree=float((lab == ref).mean()), ort_ms=ort_ms(q, evalset[0]))
            print(tag, name, report[f"{tag}-{name}"], flush=True)
    (args.out / "agreement.json").write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
