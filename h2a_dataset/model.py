"""The paper's pose-regression network (section 4, Fig. 12) built from plain ``torch.nn``.

Topology (see docs/model.md):

* ResNet-18 backbone: input block conv7x7/2 + BN + ReLU + maxpool 3x3/2 (the only pooling
  in the network), then four stages of two BasicBlocks (widths w, 2w, 4w, 8w; w = 64 by
  default; strides 1, 2, 2, 2). The backbone's global average pooling and its FC classifier
  are REMOVED, so the head sees the full (H/32) x (W/32) feature map ("maintain spatial
  resolution").
* Head: 1x1 conv 8w -> C bottleneck + BN + ReLU (keeps the flattened map small), flatten
  (C * H/32 * W/32), FC -> hidden + ReLU, FC -> 8. The output layer is linear (no final
  activation), regressing the normalised 8-vector of Table 2.

The output columns are ``PAPER_VECTOR_NAMES`` normalised by :data:`TARGET_SCALE_DEG`
(θ_in, θ_out, pitch / 90°; roll, yaw / 180°; quadrant bits as is).
Initialisation uses a private ``torch.Generator`` seeded by ``seed`` (the global torch RNG is
never touched: modules are built on the meta device and then initialised explicitly).
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np
import torch
from torch import nn

from .paper_vector import PAPER_VECTOR_NAMES

__all__ = [
    "MODEL_NAME",
    "TARGET_SCALE_DEG",
    "BasicBlock",
    "PoseNet",
    "normalise_targets",
    "denormalise",
    "paper_vector_to_array",
]

MODEL_NAME = "h2a.PoseNet"

#: Divisors that map the 8-vector (degrees / ±1) to the network's training units, in the
#: order of PAPER_VECTOR_NAMES. Every column then lies in [-1, 1].
TARGET_SCALE_DEG = (90.0, 90.0, 90.0, 180.0, 180.0, 1.0, 1.0, 1.0)


def _scale_like(y):
    if isinstance(y, torch.Tensor):
        dtype = y.dtype if y.is_floating_point() else torch.float32
        return torch.tensor(TARGET_SCALE_DEG, dtype=dtype, device=y.device)
    return np.asarray(TARGET_SCALE_DEG, dtype=np.float64)


def _check_last_dim(y):
    if y.shape[-1] != len(TARGET_SCALE_DEG):
        raise ValueError(f"expected a last dimension of 8 (the paper 8-vector), got shape {tuple(y.shape)}")


def normalise_targets(y_deg):
    """[..., 8] 8-vector in degrees (quadrant ±1) -> training units (torch or numpy in, same out)."""
    y = y_deg if isinstance(y_deg, torch.Tensor) else np.asarray(y_deg, dtype=np.float64)
    _check_last_dim(y)
    if isinstance(y, torch.Tensor) and not y.is_floating_point():
        y = y.float()
    return y / _scale_like(y)


def denormalise(y):
    """Inverse of :func:`normalise_targets`: training units -> degrees (quadrant as is)."""
    y = y if isinstance(y, torch.Tensor) else np.asarray(y, dtype=np.float64)
    _check_last_dim(y)
    return y * _scale_like(y)


def paper_vector_to_array(vec: Mapping[str, Any]) -> np.ndarray:
    """Stack ``encode_paper_vector``'s dict into an [N, 8] float64 array (degrees, quadrant ±1)."""
    quad = np.asarray(vec["quadrant"], dtype=np.float64)
    cols = [np.asarray(vec[name], dtype=np.float64) for name in PAPER_VECTOR_NAMES[:5]]
    return np.concatenate([np.stack(cols, axis=-1), quad], axis=-1)


def _conv3x3(cin: int, cout: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False)


class BasicBlock(nn.Module):
    """ResNet BasicBlock: conv3x3-BN-ReLU-conv3x3-BN + shortcut (1x1/s conv + BN when needed), ReLU."""

    expansion = 1

    def __init__(self, cin: int, cout: int, stride: int = 1):
        super().__init__()
        self.conv1 = _conv3x3(cin, cout, stride)
        self.bn1 = nn.BatchNorm2d(cout)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = _conv3x3(cout, cout)
        self.bn2 = nn.BatchNorm2d(cout)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(
                nn.Conv2d(cin, cout, 1, stride=stride, bias=False), nn.BatchNorm2d(cout)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class PoseNet(nn.Module):
    """ResNet-18 without global pooling + small FC head regressing the normalised 8-vector.

    Args:
        input_size: (H, W), both positive multiples of 32. The FC head depends on it.
        in_channels: image channels (3 for RGB renders, 1 for grayscale).
        base_width: width of the first stage (64 = ResNet-18; smaller values for fast tests).
        bottleneck_channels: C of the 1x1 conv before flattening.
        hidden: width of the hidden FC layer.
        num_outputs: 8 (the paper vector).
        seed: seed of the private generator used for initialisation.
    """

    name = MODEL_NAME
    LAYERS = (2, 2, 2, 2)

    def __init__(
        self,
        input_size: tuple[int, int] = (128, 128),
        in_channels: int = 3,
        base_width: int = 64,
        bottleneck_channels: int = 32,
        hidden: int = 512,
        num_outputs: int = 8,
        seed: int = 0,
    ):
        super().__init__()
        h, w = (int(v) for v in input_size)
        if h <= 0 or w <= 0 or h % 32 or w % 32:
            raise ValueError(f"input_size must be positive multiples of 32, got {tuple(input_size)}")
        for label, v in (("in_channels", in_channels), ("base_width", base_width),
                         ("bottleneck_channels", bottleneck_channels), ("hidden", hidden),
                         ("num_outputs", num_outputs)):
            if int(v) != v or v <= 0:
                raise ValueError(f"{label} must be a positive integer, got {v!r}")
        self.input_size = (h, w)
        self.in_channels = int(in_channels)
        self.base_width = int(base_width)
        self.bottleneck_channels = int(bottleneck_channels)
        self.hidden = int(hidden)
        self.num_outputs = int(num_outputs)
        self.feature_hw = (h // 32, w // 32)

        widths = [self.base_width * m for m in (1, 2, 4, 8)]
        with torch.device("meta"):
            # Input block: the only pooling in the network.
            self.conv1 = nn.Conv2d(self.in_channels, widths[0], 7, stride=2, padding=3, bias=False)
            self.bn1 = nn.BatchNorm2d(widths[0])
            self.relu = nn.ReLU(inplace=True)
            self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
            cin = widths[0]
            stages = []
            for i, (cout, n) in enumerate(zip(widths, self.LAYERS)):
                blocks = []
                for j in range(n):
                    blocks.append(BasicBlock(cin, cout, stride=(2 if (i > 0 and j == 0) else 1)))
                    cin = cout
                stages.append(nn.Sequential(*blocks))
            self.layer1, self.layer2, self.layer3, self.layer4 = stages
            # Head (no global pooling): bottleneck, flatten, FC-ReLU-FC (linear output).
            flat = self.bottleneck_channels * self.feature_hw[0] * self.feature_hw[1]
            self.head = nn.Sequential(
                nn.Conv2d(widths[3], self.bottleneck_channels, 1, bias=False),
                nn.BatchNorm2d(self.bottleneck_channels),
                nn.ReLU(inplace=True),
                nn.Flatten(),
                nn.Linear(flat, self.hidden),
                nn.ReLU(inplace=True),
                nn.Linear(self.hidden, self.num_outputs),
            )
        self.to_empty(device=torch.device("cpu"))
        self.reset_parameters(seed)

    # ------------------------------------------------------------------ init / config
    def reset_parameters(self, seed: int = 0) -> None:
        """Deterministic init from a private generator (He-normal convs, PyTorch-default linears)."""
        gen = torch.Generator().manual_seed(int(seed))
        with torch.no_grad():
            for m in self.modules():
                if isinstance(m, nn.Conv2d):
                    nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu", generator=gen)
                    if m.bias is not None:
                        m.bias.zero_()
                elif isinstance(m, nn.BatchNorm2d):
                    m.reset_parameters()  # weight 1, bias 0, running stats reset
                elif isinstance(m, nn.Linear):
                    nn.init.kaiming_uniform_(m.weight, a=math.sqrt(5), generator=gen)
                    bound = 1.0 / math.sqrt(m.in_features)
                    nn.init.uniform_(m.bias, -bound, bound, generator=gen)

    def config(self) -> dict[str, Any]:
        """Architecture description (JSON-able); ``PoseNet.from_config(cfg)`` rebuilds it."""
        return {
            "name": MODEL_NAME,
            "input_size": list(self.input_size),
            "in_channels": self.in_channels,
            "base_width": self.base_width,
            "bottleneck_channels": self.bottleneck_channels,
            "hidden": self.hidden,
            "num_outputs": self.num_outputs,
        }

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], seed: int = 0) -> "PoseNet":
        cfg = dict(cfg)
        name = cfg.pop("name", MODEL_NAME)
        if name != MODEL_NAME:
            raise ValueError(f"config is for model {name!r}, not {MODEL_NAME!r}")
        known = {"input_size", "in_channels", "base_width", "bottleneck_channels", "hidden", "num_outputs"}
        unknown = set(cfg) - known
        if unknown:
            raise ValueError(f"unknown PoseNet config keys: {sorted(unknown)}")
        if "input_size" in cfg:
            cfg["input_size"] = tuple(cfg["input_size"])
        return cls(**cfg, seed=seed)

    def parameter_breakdown(self) -> dict[str, int]:
        """Trainable parameter counts: backbone (input block + 4 stages), head, total."""
        head = sum(p.numel() for p in self.head.parameters())
        total = sum(p.numel() for p in self.parameters())
        return {"backbone": total - head, "head": head, "total": total}

    # ------------------------------------------------------------------ forward
    def features(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() != 4 or x.shape[1] != self.in_channels or tuple(x.shape[2:]) != self.input_size:
            raise ValueError(
                f"PoseNet expects input [N, {self.in_channels}, {self.input_size[0]}, {self.input_size[1]}], "
                f"got {tuple(x.shape)}"
            )
        return self.head(self.features(x))

    @torch.no_grad()
    def predict_degrees(self, x: torch.Tensor) -> torch.Tensor:
        """Forward pass in the current mode, returned in degrees (quadrant columns as regressed)."""
        return denormalise(self(x))
