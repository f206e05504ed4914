"""The learned keypoint heads (path B of the video feature extractor), torch.

A small encoder-decoder heatmap network: RGB (B, 3, S, S) in [0, 1] -> (B, K, S/4, S/4) sigmoid
heatmaps. Encoder: a stride-2 stem and three stride-2 stages of residual blocks (S/4 ... S/32);
decoder: two nearest-upsampling steps with lateral 1x1 skips back to S/4, then a 3x3 head.
BatchNorm everywhere (folded into the convolutions by the ONNX export in eval mode).

Target: per keypoint, a Gaussian of peak 1 (sigma ``SIGMA`` heatmap cells) at its position if
it is inside the image (also when hidden by the body, as COCO labels occluded joints), an
all-zero map otherwise, so the peak height doubles as the confidence. Loss:
mean squared error with the Gaussian's support weighted up (``1 + FG_WEIGHT * target``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

SIGMA = 1.5
FG_WEIGHT = 10.0


@dataclass
class HeadConfig:
    num_keypoints: int = 17
    input_size: int = 128
    widths: tuple[int, ...] = (16, 32, 64, 128)  # stem (S/2), S/4, S/8, S/16 ... the last is S/32
    blocks: tuple[int, ...] = (1, 1, 2, 1)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["widths"], d["blocks"] = list(self.widths), list(self.blocks)
        return d

    @property
    def stride(self) -> int:
        return 4


def conv_bn(cin: int, cout: int, k: int = 3, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, k, stride, k // 2, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class ResBlock(nn.Module):
    def __init__(self, c: int):
        super().__init__()
        self.a = conv_bn(c, c)
        self.b = nn.Sequential(nn.Conv2d(c, c, 3, 1, 1, bias=False), nn.BatchNorm2d(c))

    def forward(self, x):
        return F.relu(x + self.b(self.a(x)))


class KeypointNet(nn.Module):
    def __init__(self, c: HeadConfig):
        super().__init__()
        self.c = c
        w = c.widths
        self.stem = conv_bn(3, w[0], 3, 2)                     # S/2
        self.stages = nn.ModuleList()
        cin = w[0]
        for i, cout in enumerate(list(w[1:]) + [w[-1]]):        # S/4, S/8, S/16, S/32
            layers = [conv_bn(cin, cout, 3, 2)] + [ResBlock(cout) for _ in range(c.blocks[i])]
            self.stages.append(nn.Sequential(*layers))
            cin = cout
        d = 64
        self.lateral = nn.ModuleList([nn.Conv2d(ch, d, 1) for ch in (w[1], w[2], w[3], w[3])])
        self.smooth = nn.ModuleList([conv_bn(d, d) for _ in range(3)])
        self.head = nn.Conv2d(d, c.num_keypoints, 3, 1, 1)
        nn.init.constant_(self.head.bias, -4.0)  # start near an empty map

    def forward(self, image):
        x = self.stem(image)
        feats = []
        for st in self.stages:
            x = st(x)
            feats.append(x)
        y = self.lateral[3](feats[3])
        for i in (2, 1, 0):  # S/16, S/8, S/4
            y = F.interpolate(y, scale_factor=2.0, mode="nearest") + self.lateral[i](feats[i])
            y = self.smooth[i](y)
        return torch.sigmoid(self.head(y))


def gaussian_targets(kp: torch.Tensor, visible: torch.Tensor, size: int, stride: int, sigma: float = SIGMA) -> torch.Tensor:
    """kp (B, K, 2) input pixels (continuous), visible (B, K) -> (B, K, size/stride, size/stride)."""
    h = size // stride
    c = (torch.arange(h, dtype=torch.float32) + 0.5)  # cell centres in heatmap units
    px, py = kp[..., 0] / stride, kp[..., 1] / stride
    gx = torch.exp(-((c[None, None] - px[..., None]) ** 2) / (2 * sigma ** 2))  # (B, K, W)
    gy = torch.exp(-((c[None, None] - py[..., None]) ** 2) / (2 * sigma ** 2))  # (B, K, H)
    return gy[..., :, None] * gx[..., None, :] * visible[..., None, None].float()


def heatmap_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return ((pred - target) ** 2 * (1 + FG_WEIGHT * target)).mean() * 100.0


@dataclass
class FeatureHeadConfig:
    """A head on frozen BlazePose-lite features (see :mod:`anyact_training.stages.train_keypoints_bp`):
    ``fine`` channels at S/4 (the landmark graph's heatmap features) and ``coarse`` at S/32."""
    num_keypoints: int = 17
    input_size: int = 256
    fine: int = 32
    coarse: int = 576
    width: int = 64
    blocks: int = 2

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def stride(self) -> int:
        return 4


class FeatureHead(nn.Module):
    """(fine (B, 32, S/4, S/4), coarse (B, 576, S/32, S/32)) -> (B, K, S/4, S/4) sigmoid heatmaps:
    the fine map goes down to S/16 (two stride-2 convs), meets the coarse map (1x1, upsampled x2),
    residual blocks there, then back up with lateral skips (S/8, S/4) to a 3x3 head."""

    def __init__(self, c: FeatureHeadConfig):
        super().__init__()
        self.c = c
        w = c.width
        self.norm = nn.BatchNorm2d(c.fine)
        self.down1 = conv_bn(c.fine, 48, 3, 2)                   # S/8
        self.down2 = conv_bn(48, w, 3, 2)                        # S/16
        self.coarse = conv_bn(c.coarse, w, 1)                    # S/32
        self.blocks = nn.Sequential(*[ResBlock(w) for _ in range(c.blocks)])
        self.lat8 = nn.Conv2d(48, w, 1)
        self.smooth8 = conv_bn(w, w)
        self.lat4 = nn.Conv2d(c.fine, w, 1)
        self.smooth4 = conv_bn(w, 32, 1)
        self.head = nn.Conv2d(32, c.num_keypoints, 3, 1, 1)
        nn.init.constant_(self.head.bias, -4.0)

    def forward(self, fine, coarse):
        f = self.norm(fine)
        d8 = self.down1(f)
        y = self.down2(d8) + F.interpolate(self.coarse(coarse), scale_factor=2.0, mode="nearest")
        y = self.blocks(y)
        y = self.smooth8(F.interpolate(y, scale_factor=2.0, mode="nearest") + self.lat8(d8))
        y = self.smooth4(F.relu(F.interpolate(y, scale_factor=2.0, mode="nearest") + self.lat4(f)))
        return torch.sigmoid(self.head(y))
