"""A compact U-Net with depthwise-separable convolutions (torch).

``FacadeNet``: input ``(N, 3, H, W)`` float32 RGB normalised with :data:`MEAN` / :data:`STD`
(H, W multiples of 32); output ``(N, 3, H, W)`` logits for background / window / door.

Layout: a stride-2 stem, four more stride-2 encoder stages (1/2 … 1/32) of inverted
residual blocks (MobileNetV2-style: 1×1 expand, 3×3 depthwise, 1×1 project), a decoder
that upsamples ×2 and fuses the skip at each level, a 1×1 head at 1/2 and a final bilinear
×2. About 0.8 M parameters.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

MEAN = (0.485, 0.456, 0.406)
STD = (0.229, 0.224, 0.225)
WIDTHS = (16, 32, 64, 96, 160)


class InvertedResidual(nn.Module):
    """1×1 expand → 3×3 depthwise (stride s) → 1×1 project, residual when shapes match."""

    def __init__(self, cin: int, cout: int, stride: int = 1, expand: int = 3):
        super().__init__()
        mid = cin * expand
        self.use_res = stride == 1 and cin == cout
        self.block = nn.Sequential(
            nn.Conv2d(cin, mid, 1, bias=False), nn.BatchNorm2d(mid), nn.ReLU6(inplace=True),
            nn.Conv2d(mid, mid, 3, stride, 1, groups=mid, bias=False), nn.BatchNorm2d(mid),
            nn.ReLU6(inplace=True),
            nn.Conv2d(mid, cout, 1, bias=False), nn.BatchNorm2d(cout),
        )

    def forward(self, x):
        y = self.block(x)
        return x + y if self.use_res else y


class FacadeNet(nn.Module):
    """The shipped window/door segmentation network (see the module text)."""

    def __init__(self, n_classes: int = 3, widths: tuple[int, ...] = WIDTHS):
        super().__init__()
        w = widths
        self.stem = nn.Sequential(
            nn.Conv2d(3, w[0], 3, 2, 1, bias=False), nn.BatchNorm2d(w[0]), nn.ReLU6(inplace=True),
        )
        self.down = nn.ModuleList()
        for a, b in zip(w[:-1], w[1:]):
            self.down.append(nn.Sequential(
                InvertedResidual(a, b, 2, 2 if a < 32 else 4), InvertedResidual(b, b, 1, 3),
                *([InvertedResidual(b, b, 1, 3)] if b >= 64 else [])))
        self.up = nn.ModuleList()
        for a, b in zip(w[::-1][:-1], w[::-1][1:]):
            self.up.append(nn.Sequential(
                nn.Conv2d(a + b, b, 1, bias=False), nn.BatchNorm2d(b), nn.ReLU6(inplace=True),
                InvertedResidual(b, b, 1, 2 if b < 32 else 3)))
        self.head = nn.Conv2d(w[0], n_classes, 1)

    def forward(self, x):
        skips = [self.stem(x)]
        for d in self.down:
            skips.append(d(skips[-1]))
        y = skips.pop()
        for u in self.up:
            s = skips.pop()
            y = F.interpolate(y, scale_factor=2.0, mode="bilinear", align_corners=False)
            y = u(torch.cat([y, s], dim=1))
        y = self.head(y)
        return F.interpolate(y, scale_factor=2.0, mode="bilinear", align_corners=False)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def load_folded_onnx(model: FacadeNet, onnx_path, calibration: torch.Tensor) -> FacadeNet:
    """Load an exported FacadeNet (ONNX, batch norm folded into the convolutions) back into
    ``model`` so that training can go on from it; returns ``model``.

    The export folds each batch norm into the convolution before it, so the ONNX file holds
    a weight and a bias per convolution and no normalisation statistics. The weights go
    into the convolutions unchanged; each batch norm is then set to be the identity plus
    the folded bias in evaluation mode, with running statistics measured on
    ``calibration`` (a normalised ``(N, 3, H, W)`` batch of training images): mean μ and
    variance σ² of the convolution output, γ = √(σ² + ε), β = μ + bias. The network then
    computes what the ONNX file computes (evaluation mode), and in training mode batch
    statistics close to μ, σ² keep it there, instead of normalising layers that learnt to
    work without normalisation.
    """
    import onnx
    from onnx import numpy_helper

    proto = onnx.load(str(onnx_path))
    inits = {i.name: np.array(numpy_helper.to_array(i)) for i in proto.graph.initializer}
    convs = [n for n in proto.graph.node if n.op_type == "Conv"]
    modules = [m for m in model.modules() if isinstance(m, nn.Conv2d)]
    if len(convs) != len(modules):
        raise ValueError(f"{onnx_path}: {len(convs)} convolutions, FacadeNet has {len(modules)}: "
                         "not an export of this network")
    # each convolution's batch norm: the module registered right after it in its Sequential
    follows = {}
    for seq in model.modules():
        if isinstance(seq, nn.Sequential):
            kids = list(seq)
            for a, b in zip(kids[:-1], kids[1:]):
                if isinstance(a, nn.Conv2d) and isinstance(b, nn.BatchNorm2d):
                    follows[a] = b
    biases = {}
    with torch.no_grad():
        for node, conv in zip(convs, modules):
            w = inits[node.input[1]]
            if tuple(w.shape) != tuple(conv.weight.shape):
                raise ValueError(f"{onnx_path}: convolution {node.name} has weight {w.shape}, "
                                 f"FacadeNet expects {tuple(conv.weight.shape)}")
            conv.weight.copy_(torch.from_numpy(w))
            b = torch.from_numpy(inits[node.input[2]]) if len(node.input) > 2 else torch.zeros(w.shape[0])
            if conv in follows:
                bn = follows[conv]
                bn.reset_parameters()
                bn.running_var.fill_(1.0 - bn.eps)  # γ = 1, β = 0, var + ε = 1: identity
                bn.weight.fill_(1.0)
                bn.bias.zero_()
                biases[bn] = b
            elif conv.bias is not None:
                conv.bias.copy_(b)
            else:
                raise ValueError(f"{onnx_path}: convolution {node.name} has a bias FacadeNet cannot hold")
        stats = {}

        def grab(bn):
            def hook(_mod, inputs):
                z = inputs[0]
                stats[bn] = (z.mean((0, 2, 3)), z.var((0, 2, 3), unbiased=False))
            return hook

        handles = [bn.register_forward_pre_hook(grab(bn)) for bn in biases]
        model.eval()
        for bn, b in biases.items():  # first pass: identity norms, the folded network
            bn.bias.copy_(b)
        model(calibration)
        for h in handles:
            h.remove()
        for bn, b in biases.items():
            mu, var = stats[bn]
            bn.running_mean.copy_(mu)
            bn.running_var.copy_(var)
            bn.weight.copy_(torch.sqrt(var + bn.eps))
            bn.bias.copy_(mu + b)
    return model
