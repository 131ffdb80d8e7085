"""tract against onnxruntime, layer by layer, on one image: for every QuantizeLinear / QLinearConv
output of an int8 model (and the logits), the share of elements that differ and by how much.

    python training/int8_layers.py [--model models/spacer-seg-int8.onnx] [--image models/fixtures/tile00.png]
                                   [--ort-default]

Runs the `tract_dump` example (`cargo build --release -p sagscope-firmware --example tract_dump`
first) and onnxruntime with the same tensors added as graph outputs. onnxruntime runs the graph as
written (`sagseg.evaluate.session`'s disabled transformers) unless `--ort-default`. This is how
session 16 found that the 0.5 % of argmax cells on which the two disagreed came from onnxruntime:
its AVX2 u8 × s8 kernel saturated 4 % of the stem's outputs, and its `WeightBiasQuantization`
transformer quantized the float depthwise convs (`sagseg/quantize.py`, `sagseg/evaluate.py`).
"""
import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper
from PIL import Image

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "training"))
from sagseg.evaluate import session  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, default=ROOT / "models" / "spacer-seg-int8.onnx")
    ap.add_argument("--image", type=Path, default=ROOT / "models" / "fixtures" / "tile00.png")
    ap.add_argument("--ort-default", action="store_true", help="onnxruntime with all its transformers")
    ap.add_argument("--tract-dump", type=Path, default=ROOT / "target" / "release" / "examples" / "tract_dump")
    args = ap.parse_args()

    m = onnx.load(str(args.model))
    elem = {i.name: i.data_type for i in m.graph.initializer}
    names, types = [], {}
    for n in m.graph.node:
        if n.op_type in ("QuantizeLinear", "QLinearConv"):
            zp = n.input[2] if n.op_type == "QuantizeLinear" else n.input[7]
            names.append(n.output[0])
            types[n.output[0]] = elem.get(zp, TensorProto.UINT8)
    names.append(m.graph.output[0].name)
    types[names[-1]] = TensorProto.FLOAT
    have = {o.name for o in m.graph.output}
    for n in names:
        if n not in have:
            m.graph.output.append(helper.make_tensor_value_info(n, types[n], None))
    s = session(m.SerializeToString(), 1, as_written=not args.ort_default)
    img = np.asarray(Image.open(args.image).convert("RGB"))
    x = (img.astype(np.float32) / 255.0).transpose(2, 0, 1)[None]
    ref = dict(zip([o.name for o in s.get_outputs()], s.run(None, {"image": x})))

    with tempfile.TemporaryDirectory() as d:
        subprocess.run([str(args.tract_dump), str(args.model), str(args.image), d, *names], check=True,
                       stdout=subprocess.DEVNULL)
        print(f"{'tensor':50s} {'differ':>8s} {'> 1 step':>9s} {'max':>8s}")
        for n in names:
            a = ref[n]
            b = np.fromfile(Path(d) / f"{n.replace('/', '_')}.bin", a.dtype).reshape(a.shape)
            diff = np.abs(a.astype(np.float64) - b.astype(np.float64))
            print(f"{n:50s} {np.mean(diff > 0):8.3%} {np.mean(diff > 1):9.3%} {diff.max():8.4g}")
        lg = ref[names[-1]][0]
        tr = np.fromfile(Path(d) / f"{names[-1].replace('/', '_')}.bin", np.float32).reshape(lg.shape)
        agree = np.mean(lg.argmax(0) == tr.argmax(0))
        print(f"argmax agreement {agree:.3%} ({args.image.name})")


if __name__ == "__main__":
    main()
