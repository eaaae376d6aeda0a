"""ResNet image backbone (He et al., 2016) with torchvision's state_dict key names.

Paper Section III-A: a shared ResNet-50 (RCT-AD-T) or ResNet-101 (RCT-AD-L) encodes each camera.
The module tree mirrors torchvision's `resnet{18,34,50,101}` (`conv1`, `bn1`, `layer1.0.conv1`,
`layer1.0.downsample.0`, ..., optional `fc`), so a local torchvision ImageNet file loads with strict
key matching (`load_torchvision_weights`). Bottleneck blocks put the stride on the 3x3 conv (ResNet v1.5,
as torchvision does).
"""
from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from rctad.errors import UserError

# depth -> (block kind, blocks per stage)
_SPECS = {
    18: ("basic", (2, 2, 2, 2)),
    34: ("basic", (3, 4, 6, 3)),
    50: ("bottleneck", (3, 4, 6, 3)),
    101: ("bottleneck", (3, 4, 23, 3)),
}
STAGE_WIDTHS = (64, 128, 256, 512)


def _conv3x3(cin: int, cout: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False)


def _conv1x1(cin: int, cout: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, 1, stride=stride, bias=False)


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, cin: int, width: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = _conv3x3(cin, width, stride)
        self.bn1 = nn.BatchNorm2d(width)
        self.conv2 = _conv3x3(width, width)
        self.bn2 = nn.BatchNorm2d(width)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, cin: int, width: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = _conv1x1(cin, width)
        self.bn1 = nn.BatchNorm2d(width)
        self.conv2 = _conv3x3(width, width, stride)
        self.bn2 = nn.BatchNorm2d(width)
        self.conv3 = _conv1x1(width, width * self.expansion)
        self.bn3 = nn.BatchNorm2d(width * self.expansion)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        return self.relu(out + identity)


class ResNet(nn.Module):
    """ResNet trunk returning the feature maps of the stages in `out_indices` (0 = layer1 ... 3 = layer4).

    forward: images (N, 3, H, W) -> list of (N, C_k, H / s_k, W / s_k), s_k = 4 * 2**k.
    `frozen_bn`: BatchNorm layers stay in eval mode and their affine parameters are not trained
    (the usual choice when fine-tuning ImageNet weights at small batch). `with_fc` adds torchvision's
    classifier so a full checkpoint loads strictly; the BEV model does not use it.
    """

    def __init__(self, depth: int, out_indices: tuple[int, ...] = (1, 2, 3), frozen_bn: bool = False,
                 with_fc: bool = False):
        super().__init__()
        if depth not in _SPECS:
            raise UserError(f"ResNet depth must be one of {sorted(_SPECS)}, got {depth}")
        if not out_indices or any(i not in (0, 1, 2, 3) for i in out_indices):
            raise UserError(f"ResNet out_indices must be a non-empty subset of 0..3, got {out_indices}")
        kind, blocks = _SPECS[depth]
        block = BasicBlock if kind == "basic" else Bottleneck
        self.depth, self.out_indices, self.frozen_bn = depth, tuple(out_indices), frozen_bn
        self.conv1 = nn.Conv2d(3, 64, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        cin = 64
        for k, (width, n) in enumerate(zip(STAGE_WIDTHS, blocks)):
            layer, cin = _make_stage(block, cin, width, n, stride=1 if k == 0 else 2)
            self.add_module(f"layer{k + 1}", layer)
        self.out_channels = [w * block.expansion for w in STAGE_WIDTHS]
        self.out_channels = [self.out_channels[i] for i in self.out_indices]
        self.fc = nn.Linear(512 * block.expansion, 1000) if with_fc else None
        _init_weights(self)
        if frozen_bn:
            for m in self.modules():
                if isinstance(m, nn.BatchNorm2d):
                    m.weight.requires_grad_(False)
                    m.bias.requires_grad_(False)

    def train(self, mode: bool = True) -> "ResNet":
        super().train(mode)
        if self.frozen_bn:
            for m in self.modules():
                if isinstance(m, nn.BatchNorm2d):
                    m.eval()
        return self

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))  # (N, 64, H/4, W/4)
        feats = []
        for k in range(4):
            x = getattr(self, f"layer{k + 1}")(x)
            if k in self.out_indices:
                feats.append(x)
            if k >= max(self.out_indices):
                break
        return feats


def _make_stage(block, cin: int, width: int, n: int, stride: int) -> tuple[nn.Sequential, int]:
    cout = width * block.expansion
    downsample = None
    if stride != 1 or cin != cout:
        downsample = nn.Sequential(_conv1x1(cin, cout, stride), nn.BatchNorm2d(cout))
    layers = [block(cin, width, stride, downsample)]
    layers += [block(cout, width) for _ in range(n - 1)]
    return nn.Sequential(*layers), cout


def _init_weights(model: nn.Module) -> None:
    for m in model.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
        elif isinstance(m, nn.BatchNorm2d):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)


def load_torchvision_weights(model: ResNet, path: str | Path) -> None:
    """Load a torchvision-format ResNet state_dict file (safe loading: tensors only).

    `fc.*` keys are dropped when the model has no classifier; `num_batches_tracked` buffers may be
    absent (older torchvision files). Any other missing or unexpected key raises a UserError naming them.
    """
    path = Path(path)
    if path.is_dir():
        raise UserError(f"pretrained backbone file '{path}' is a folder; pass the .pth file in it")
    if not path.is_file():
        raise UserError(f"pretrained backbone file '{path}' does not exist; fix model.pretrained or leave it empty")
    from rctad.runtime.checkpoint import load_weights_only
    state = load_weights_only(path, "pretrained backbone file")
    if isinstance(state, dict) and "state_dict" in state and isinstance(state["state_dict"], dict):
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise UserError(f"pretrained backbone file '{path}' holds a {type(state).__name__}, not a state_dict")
    if model.fc is None:
        state = {k: v for k, v in state.items() if not k.startswith("fc.")}
    own = model.state_dict()
    missing = sorted(k for k in own if k not in state and not k.endswith("num_batches_tracked"))
    unexpected = sorted(k for k in state if k not in own)
    if missing or unexpected:
        raise UserError(
            f"pretrained file '{path}' does not fit ResNet-{model.depth}: "
            f"missing keys {_short(missing)}, unexpected keys {_short(unexpected)}; "
            f"pass a torchvision resnet{model.depth} state_dict")
    bad = sorted(k for k in state if tuple(state[k].shape) != tuple(own[k].shape))
    if bad:
        raise UserError(f"pretrained file '{path}' has wrong shapes for ResNet-{model.depth}: {_short(bad)}")
    model.load_state_dict(state, strict=False)


def _short(keys: list[str], n: int = 5) -> str:
    if not keys:
        return "none"
    more = f" (+{len(keys) - n} more)" if len(keys) > n else ""
    return ", ".join(keys[:n]) + more
