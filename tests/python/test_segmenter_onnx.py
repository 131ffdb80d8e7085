"""Reference checks of the committed segmenter with onnxruntime (the tract side is
firmware/tests/segment_fixtures.rs).

Needs: onnxruntime, onnx, numpy, pillow (pinned in training/requirements.txt).
"""

import hashlib
import json
import pathlib
import sys

import numpy as np
import pytest

ort = pytest.importorskip("onnxruntime")
onnx = pytest.importorskip("onnx")
Image = pytest.importorskip("PIL.Image")
pytest.importorskip("pycocotools")

ROOT = pathlib.Path(__file__).resolve().parents[2]
MODELS = ROOT / "models"
sys.path.insert(0, str(ROOT / "training"))
from sagseg.evaluate import session  # noqa: E402


def manifest():
    return json.loads((MODELS / "fixtures" / "manifest.json").read_text())


def tile(name):
    return np.asarray(Image.open(MODELS / "fixtures" / f"{name}.png").convert("RGB"))


def run(path, img):
    """The project's onnxruntime session (`sagseg.evaluate.session`: the graph as written)."""
    x = img.astype(np.float32).transpose(2, 0, 1)[None] / 255.0
    return session(str(path), 1).run(None, {"image": x})[0][0]


def test_manifest_hashes_match_committed_models():
    m = manifest()
    for tag in ("int8", "fp32"):
        data = (MODELS / f"spacer-seg-{tag}.onnx").read_bytes()
        assert hashlib.sha256(data).hexdigest() == m[f"{tag}_sha256"], tag


@pytest.mark.parametrize("tag", ["int8", "fp32"])
def test_stored_argmax_reproduces(tag):
    m = manifest()
    agree = total = 0
    for t in m["tiles"]:
        img = tile(t["name"])
        logits = run(MODELS / f"spacer-seg-{tag}.onnx", img)
        assert logits.shape == (3, t["out_height"], t["out_width"])
        expected = np.frombuffer((MODELS / "fixtures" / f"{t['name']}.{tag}.argmax.u8").read_bytes(), np.uint8)
        got = logits.argmax(0).astype(np.uint8).ravel()
        agree += int((got == expected).sum())
        total += got.size
    # Both reproduce exactly where they were written (AMD EPYC, AVX2). The int8 model's integer part is
    # exact on any CPU (s8 activations, `test_int8_convs_are_exact_in_onnxruntime`); its float islands
    # (depthwise convs, head) may round differently with another instruction set, hence not 100 %.
    assert agree / total >= 0.999, f"{tag}: {agree}/{total} = {agree / total:.4%}"


def _conv_exact(xq, x_zp, w, w_zp, bias, strides, kernel):
    """QLinearConv's accumulator in exact integers (group 1, no padding, no dilation)."""
    c, h, wd = xq.shape
    kh, kw = kernel
    sh, sw = strides
    oh, ow = (h - kh) // sh + 1, (wd - kw) // sw + 1
    x = xq.astype(np.int64) - int(x_zp)
    cols = np.empty((oh * ow, c * kh * kw), np.int64)
    for i in range(kh):
        for j in range(kw):
            patch = x[:, i : i + sh * oh : sh, j : j + sw * ow : sw]  # c × oh × ow
            cols[:, np.arange(c) * kh * kw + i * kw + j] = patch.reshape(c, -1).T
    wm = w.reshape(w.shape[0], -1).astype(np.int64) - w_zp.astype(np.int64).reshape(-1, 1)
    return (cols @ wm.T + bias).T.reshape(w.shape[0], oh, ow)


def test_int8_convs_are_exact_in_onnxruntime():
    """Every QLinearConv of the committed int8 model, as onnxruntime runs it, against the exact integer
    convolution of its own input. onnxruntime's AVX2 u8 × s8 kernel saturates pairs of products in 16-bit
    lanes (with u8 activations 4 % of the stem's outputs came out up to 30 steps off on an AVX2 CPU
    without VNNI); the model's s8 activations avoid that kernel, so the reference that tract is held to
    (`firmware/tests/segment_fixtures.rs`) is the network as written. Rounding of the requantization
    scale may differ by one step on a rare output."""
    from onnx import helper, numpy_helper

    m = onnx.load(str(MODELS / "spacer-seg-int8.onnx"))
    init = {t.name: numpy_helper.to_array(t) for t in m.graph.initializer}
    convs = [n for n in m.graph.node if n.op_type == "QLinearConv"]
    assert convs
    elem = {t.name: t.type.tensor_type.elem_type for t in m.graph.value_info}
    for n in convs:
        for name in (n.input[0], n.output[0]):
            dtype = elem.get(name) or onnx.helper.np_dtype_to_tensor_dtype(init[n.input[2]].dtype)
            m.graph.output.append(helper.make_tensor_value_info(name, dtype, None))
    s = session(m.SerializeToString(), 1)
    x = tile(manifest()["tiles"][0]["name"]).astype(np.float32).transpose(2, 0, 1)[None] / 255.0
    names = [o.name for o in s.get_outputs()]
    out = dict(zip(names, s.run(None, {"image": x})))
    for n in convs:
        attr = {a.name: helper.get_attribute_value(a) for a in n.attribute}
        assert attr.get("group", 1) == 1 and not any(attr.get("pads", [0])), n.name
        assert all(d == 1 for d in attr.get("dilations", [1, 1])), n.name
        x_s, x_zp, w, w_s, w_zp, y_s, y_zp = (init[i] for i in n.input[1:8])
        bias = init[n.input[8]].astype(np.int64) if len(n.input) > 8 else 0
        acc = _conv_exact(out[n.input[0]][0], x_zp, w, np.atleast_1d(w_zp), bias, attr["strides"],
                          attr["kernel_shape"])
        scale = (np.float32(x_s) * np.asarray(w_s, np.float32) / np.float32(y_s)).reshape(-1, 1, 1)
        info = np.iinfo(out[n.output[0]].dtype)
        want = np.clip(np.rint(acc.astype(np.float64) * scale) + int(y_zp), info.min, info.max)
        diff = np.abs(want - out[n.output[0]][0].astype(np.int64))
        assert diff.max() <= 1 and (diff > 0).mean() <= 1e-3, (
            f"{n.name}: {(diff > 0).mean():.3%} of the outputs differ, by up to {diff.max()}")


def test_int8_graph_is_tract_friendly():
    """QLinearConv chains only: no QDQ around Conv, no Microsoft-only QLinearAdd/Concat."""
    g = onnx.load(str(MODELS / "spacer-seg-int8.onnx")).graph
    ops = [n.op_type for n in g.node]
    domains = {n.domain for n in g.node}
    # Float Convs: only the logits head (the Conv feeding the final DepthToSpace) and the depthwise
    # ones (tract 0.23 has no int8 depthwise kernel; see training/sagseg/quantize.py).
    assert "QLinearConv" in ops
    last = next(n for n in g.node if g.output[0].name in n.output)
    assert last.op_type == "DepthToSpace"
    for n in g.node:
        if n.op_type == "Conv":
            group = next((a.i for a in n.attribute if a.name == "group"), 1)
            assert group > 1 or last.input[0] == n.output[0], n.name
    assert sum(1 for n in g.node if n.op_type == "Conv" and last.input[0] == n.output[0]) <= 1
    assert not {"QLinearAdd", "QLinearConcat", "Concat", "Resize"} & set(ops)
    assert domains <= {"", "ai.onnx"}


def test_int8_agrees_with_fp32_on_fixtures():
    m = manifest()
    agree = total = 0
    for t in m["tiles"]:
        a = np.frombuffer((MODELS / "fixtures" / f"{t['name']}.int8.argmax.u8").read_bytes(), np.uint8)
        b = np.frombuffer((MODELS / "fixtures" / f"{t['name']}.fp32.argmax.u8").read_bytes(), np.uint8)
        agree += int((a == b).sum())
        total += a.size
    # Measured with the committed model: 99.72 % (int8 vs fp32, both onnxruntime; the int8 − fp32 AP
    # difference on the test set is +0.15 points). With u8 activations, saturated by onnxruntime's AVX2
    # kernel, it was 98.88 %.
    assert agree / total >= 0.995
