"""The spacer segmentation network ("SagSeg").

A small fully-convolutional net shaped for tract's int8 path:

* a patchify stem (4x4 convolution, stride 4) so the only convolution that touches the
  full-resolution image has a patch matrix the size of the input itself,
* every later layer at 1/4, 1/8 or 1/16 resolution is a 1x1 convolution or a depthwise 3x3
  convolution (no dense 3x3 convolution, so no 9x im2col copy in the int8 kernels),
* skip connections are additions (no concat: tract rejects QLinearConcat), and upsampling is
  a 1x1 convolution followed by DepthToSpace (no Resize), so the quantized graph is
  QLinearConv chains with a few float Add / DepthToSpace islands,
* logits at stride 2: the 1/4-resolution head predicts a 2x2 block of logits per cell
  (1x1 conv to 12 channels + DepthToSpace(2)).

Input: float32 NCHW RGB in [0, 1] (u8 / 255). Output "logits": float32 [N, 3, H/2, W/2]
(class 0 background, 1 conductor, 2 spacer). H and W must be multiples of 16.
"""

from __future__ import annotations

import torch
from torch import nn
import torch.nn.functional as F

OUTPUT_STRIDE = 2
SIZE_MULTIPLE = 16
NUM_CLASSES = 3


class ConvBN(nn.Module):
    """Conv2d + BatchNorm for training; `fuse()` folds the BN into the conv for export."""

    def __init__(self, cin: int, cout: int, k: int, stride: int = 1, padding: int = 0,
                 dilation: int = 1, groups: int = 1):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, stride=stride, padding=padding, dilation=dilation,
                              groups=groups)
        self.bn = nn.BatchNorm2d(cout)

    def forward(self, x):
        return self.bn(self.conv(x))

    def fuse(self):
        if isinstance(self.bn, nn.Identity):  # already folded
            return
        self.conv = torch.nn.utils.fusion.fuse_conv_bn_eval(self.conv.eval(), self.bn.eval())
        self.bn = nn.Identity()


def fuse_bn(model: nn.Module) -> nn.Module:
    """Folds every BatchNorm into its convolution (in place, eval mode)."""
    model.eval()
    for m in model.modules():
        if isinstance(m, ConvBN):
            m.fuse()
    return model


class DwBlock(nn.Module):
    """Depthwise 3x3 + ReLU, pointwise 1x1 + ReLU, residual add."""

    def __init__(self, ch: int, dilation: int = 1):
        super().__init__()
        self.dw = ConvBN(ch, ch, 3, padding=dilation, dilation=dilation, groups=ch)
        self.pw = ConvBN(ch, ch, 1)

    def forward(self, x):
        y = F.relu(self.dw(x))
        y = F.relu(self.pw(y))
        return x + y


class Up(nn.Module):
    """1x1 conv to out_ch*4 channels and DepthToSpace(2): a learned 2x upsampling."""

    def __init__(self, in_ch: int, out_ch: int):
        super().__init__()
        self.pw = ConvBN(in_ch, out_ch * 4, 1)

    def forward(self, x):
        return F.pixel_shuffle(F.relu(self.pw(x)), 2)


class SagSeg(nn.Module):
    """`c2 = 0`: the patchify stem (4×4, stride 4) and a head at 1/4 resolution that predicts a 2×2
    block of logits per cell. `c2 > 0`: a 1/2-resolution branch — a 2×2 stride-2 stem to `c2`
    channels and one block, a 2×2 stride-2 conv down to 1/4, and the decoder goes one level further
    up (1/4 → 1/2, added to the branch) with its head block and a plain 1×1 head at 1/2 resolution:
    features that see single 2-px cells, meant for thin far spacers and their centroids (measured worse
    on both, session 8: `models/notes.md`)."""

    def __init__(self, c4: int = 32, c8: int = 48, c16: int = 64, c2: int = 0):
        super().__init__()
        self.c2 = c2
        if c2:
            self.stem2 = ConvBN(3, c2, 2, stride=2)
            self.b2 = DwBlock(c2)
            self.stem = ConvBN(c2, c4, 2, stride=2)
        else:
            self.stem = ConvBN(3, c4, 4, stride=4)
        self.b4 = nn.Sequential(DwBlock(c4), DwBlock(c4))
        self.down8 = ConvBN(c4, c8, 2, stride=2)
        self.b8 = nn.Sequential(DwBlock(c8), DwBlock(c8, dilation=2))
        self.down16 = ConvBN(c8, c16, 2, stride=2)
        self.b16 = nn.Sequential(DwBlock(c16), DwBlock(c16, dilation=2), DwBlock(c16, dilation=4))
        self.up16 = Up(c16, c8)
        self.up8 = Up(c8, c4)
        if c2:
            self.up4 = Up(c4, c2)
            self.head_blk = DwBlock(c2)
            self.head = nn.Conv2d(c2, NUM_CLASSES, 1)
        else:
            self.head_blk = DwBlock(c4)
            self.head = nn.Conv2d(c4, NUM_CLASSES * OUTPUT_STRIDE * OUTPUT_STRIDE, 1)

    def forward(self, x):
        if self.c2:
            s2 = self.b2(F.relu(self.stem2(x)))
            s4 = self.b4(F.relu(self.stem(s2)))
        else:
            s4 = self.b4(F.relu(self.stem(x)))
        s8 = self.b8(F.relu(self.down8(s4)))
        s16 = self.b16(F.relu(self.down16(s8)))
        u8 = s8 + self.up16(s16)
        u4 = s4 + self.up8(u8)
        if self.c2:
            return self.head(self.head_blk(s2 + self.up4(u4)))
        return F.pixel_shuffle(self.head(self.head_blk(u4)), OUTPUT_STRIDE)


def equalize_channels(model: nn.Module) -> nn.Module:
    """Cross-layer equalization (Nagel et al., "Data-free quantization", 2019) of every DwBlock,
    on a BN-folded model, in place: channel c of the depthwise conv is divided by s_c and input
    channel c of the following 1x1 conv multiplied by it (ReLU(x / s) = ReLU(x) / s for s > 0), with
    s_c = sqrt(r1_c / r2_c) from the two weight ranges, so both end with range sqrt(r1_c r2_c). The
    function is unchanged; per-tensor int8 weights then lose ≈ 1 AP point instead of ≈ 12."""
    for m in model.modules():
        if isinstance(m, DwBlock):
            w1, b1, w2 = m.dw.conv.weight.data, m.dw.conv.bias.data, m.pw.conv.weight.data
            r1 = w1.abs().amax(dim=(1, 2, 3))
            r2 = w2.abs().amax(dim=(0, 2, 3))
            s = torch.sqrt(r1 / r2.clamp_min(1e-12)).clamp(1e-3, 1e3)
            w1 /= s.view(-1, 1, 1, 1)
            b1 /= s
            w2 *= s.view(1, -1, 1, 1)
    return model


def count_params(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def macs_per_input_pixel(model: nn.Module, size: int = 256) -> float:
    """Multiply-accumulates per input pixel, counted with forward hooks on every Conv2d."""
    total = 0

    def hook(mod, inp, out):
        nonlocal total
        k = mod.kernel_size[0] * mod.kernel_size[1] * (mod.in_channels // mod.groups)
        total += out.numel() * k

    hs = [m.register_forward_hook(hook) for m in model.modules() if isinstance(m, nn.Conv2d)]
    # In eval mode: a forward pass in training mode would move the BatchNorm running statistics
    # towards those of the zero image (this corrupted resumed / export-only weights before).
    was_training = model.training
    model.eval()
    with torch.no_grad():
        model(torch.zeros(1, 3, size, size))
    model.train(was_training)
    for h in hs:
        h.remove()
    return total / (size * size)


def export_onnx(model: nn.Module, path: str, size: int = 256) -> None:
    """Export with symbolic H and W (tract is given a concrete shape per tile size at load).
    BatchNorms are folded into the convolutions first (the graph is Conv/Relu/Add/DepthToSpace),
    then the depthwise / pointwise pairs are equalized (`equalize_channels`) for int8."""
    import copy

    model = equalize_channels(fuse_bn(copy.deepcopy(model)))
    dummy = torch.zeros(1, 3, size, size)
    torch.onnx.export(
        model,
        (dummy,),
        path,
        input_names=["image"],
        output_names=["logits"],
        dynamic_axes={"image": {0: "n", 2: "h", 3: "w"}, "logits": {0: "n", 2: "oh", 3: "ow"}},
        opset_version=13,
        dynamo=False,
    )
