"""A compact U-Net with depthwise-separable convolutions (torch).

``FacadeNet``: input ``(N, 3, H, W)`` float32 RGB normalised with :data:`MEAN` / :data:`STD`
(H, W multiples of 32); output ``(N, 3, H, W)`` logits for background / window / door.

Layout: a stride-2 stem, four more stride-2 encoder stages (1/2 … 1/32) of inverted
residual blocks (MobileNetV2-style: 1×1 expand, 3×3 depthwise, 1×1 project), a decoder
that upsamples ×2 and fuses the skip at each level, a 1×1 head at 1/2 and a final bilinear
×2. About 0.8 M parameters.
"""

from __future__ import annotations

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
