"""Static int8 quantization with onnxruntime, in the form tract 0.23 runs as real int8 kernels.

QOperator format, only Conv (and the Relu that follow them, which onnxruntime folds into the
QLinearConv output range) quantized: the result is chains of QLinearConv with s8 activations
and a few float islands (the residual Add and DepthToSpace), each entered through
DequantizeLinear and left through QuantizeLinear. No QLinearAdd / QLinearConcat (Microsoft-only
ops that tract rejects) and no QDQ pairs (tract 0.23 does not fuse them).

Activations are **s8** (asymmetric), weights s8 symmetric, both per tensor. With u8 activations
(onnxruntime's default, shipped until session 16) onnxruntime's AVX2 u8×s8 kernel adds pairs of
products in saturating 16-bit lanes (`vpmaddubsw`): on an AVX2 CPU without VNNI 4 % of the stem's
outputs came out up to 30 steps off the exact result (the patchify stem sees u8 pixels up to 255
against weights up to 127), so the int8 metrics and the fixtures were those of a saturated
network that tract (exact) does not compute, and tract agreed with them on 99.51 % of the cells.
s8 × s8 is exact in onnxruntime on AVX2 and VNNI alike and costs tract nothing (its AVX2 kernel
is i8 × i8 either way): tract and onnxruntime then agree on every fixture cell. Asymmetric u8
weights are exact too but need per-pixel activation sums in tract (3.3× slower); 7-bit weights
(`reduce_range`) avoid the saturation but cost 1 AP point.
"""

from __future__ import annotations

from typing import Iterable

import numpy as np
from onnxruntime.quantization import (
    CalibrationDataReader,
    CalibrationMethod,
    QuantFormat,
    QuantType,
    quantize_static,
)


class TileReader(CalibrationDataReader):
    def __init__(self, tiles: Iterable[np.ndarray], input_name: str = "image"):
        self._it = iter([{input_name: t[None].astype(np.float32)} for t in tiles])

    def get_next(self):
        return next(self._it, None)


def quantize(
    fp32_path: str,
    int8_path: str,
    calib_tiles: Iterable[np.ndarray],
    per_channel: bool = False,
    weight_type: QuantType = QuantType.QInt8,
    method: CalibrationMethod = CalibrationMethod.MinMax,
    exclude: list[str] | None = None,
) -> dict:
    """Quantize `fp32_path` into `int8_path`; returns the settings for the model card.
    `exclude`: Conv nodes left in float (the logits head, see `head_conv`)."""
    settings = dict(
        quant_format=QuantFormat.QOperator,
        op_types_to_quantize=["Conv", "Relu"],
        per_channel=per_channel,
        activation_type=QuantType.QInt8,
        weight_type=weight_type,
        calibrate_method=method,
        extra_options={"ActivationSymmetric": False, "WeightSymmetric": True},
        nodes_to_exclude=list(exclude or []),
    )
    quantize_static(fp32_path, int8_path, TileReader(calib_tiles), **settings)
    return {
        "format": "QOperator (QLinearConv; Add, DepthToSpace and the float_nodes stay float)",
        "ops_quantized": "Conv, Relu (folded), except float_nodes",
        "activations": "int8 asymmetric, per tensor",
        "weights": f"{weight_type.name} symmetric, {'per channel' if per_channel else 'per tensor'}",
        "calibration": method.name,
        "float_nodes": list(exclude or []),
    }


def head_conv(fp32_path: str) -> list[str]:
    """The Conv that produces the logits (before the final DepthToSpace). Left in float, its
    logits are not rounded to u8 steps: with a quantized head, one-LSB requantization
    differences between runtimes flip near-tie argmaxes (tract vs onnxruntime agreed on
    99.78 % of the cells with it, 99.9 % is the target)."""
    import onnx

    g = onnx.load(fp32_path).graph
    producer = {o: n for n in g.node for o in n.output}
    n = producer.get(g.output[0].name)
    while n is not None and n.op_type != "Conv":
        n = producer.get(n.input[0])
    return [n.name] if n is not None else []


def depthwise_convs(fp32_path: str) -> list[str]:
    """The depthwise (group > 1) Conv nodes. Left in float: tract 0.23 has no int8 depthwise kernel
    (a depthwise QLinearConv becomes one M = 1 int8 matmul per channel), so in float they run
    ≈ 2.4× faster, and the int8 model scores as well or better (they are 3×3 with 1 input channel
    each: cheap in float, the most sensitive to per-tensor weight scales)."""
    import onnx

    return [n.name for n in onnx.load(fp32_path).graph.node
            if n.op_type == "Conv" and any(a.name == "group" and a.i > 1 for a in n.attribute)]
