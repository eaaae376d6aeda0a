"""AdamW with a backbone learning-rate multiplier and a cosine schedule with linear warm-up
(Section IV-B: AdamW, lr 1e-4, weight decay 1e-3, cosine).

Stage 2 may fine-tune perception gentler than it trains what stage 1 left untrained (the planner and
RCA's gate, bank and fusion): `stage2_perception_lr_mult` scales the lr of the BEV encoder (backbone
included), the detection / segmentation head, the map head and the perspective auxiliary in stage 2
only; at 0 they are frozen (`frozen_in_stage`: no gradient is computed and their BatchNorm
statistics stay). Not in the paper (which gives one lr); the tiny-synth recipe uses it
(docs/shipped-model.md)."""
from __future__ import annotations

import math

import torch
from torch import nn

from rctad.config import TrainConfig


PERCEPTION_MODULES = ("encoder", "det_seg", "map_head", "perspective")   # top-level names in RCTAD


def lr_multiplier(name: str, cfg: TrainConfig, stage: int) -> float:
    """The factor on cfg.lr of the parameter `name` in `stage`."""
    mult = cfg.backbone_lr_mult if ".backbone." in f".{name}" else 1.0
    if stage == 2 and name.split(".", 1)[0] in PERCEPTION_MODULES:
        mult *= cfg.stage2_perception_lr_mult
    return mult


def frozen_in_stage(cfg: TrainConfig, stage: int) -> tuple[str, ...]:
    """The top-level modules of RCTAD that `stage` does not train: the perception modules in stage 2
    when `stage2_perception_lr_mult` is 0, none otherwise."""
    return PERCEPTION_MODULES if stage == 2 and cfg.stage2_perception_lr_mult == 0 else ()


def freeze_for_stage(model: nn.Module, cfg: TrainConfig, stage: int) -> None:
    """requires_grad off on the modules `frozen_in_stage` names, on for every other parameter."""
    frozen = frozen_in_stage(cfg, stage)
    for name, p in model.named_parameters():
        p.requires_grad_(name.split(".", 1)[0] not in frozen)


def param_groups(model: nn.Module, cfg: TrainConfig, stage: int = 1) -> list[dict]:
    """One group per (lr factor, decay): norms and biases without weight decay unless
    `decay_norms_biases` (the paper gives one weight decay and says nothing of which parameters)."""
    groups: dict[tuple[float, bool], list[nn.Parameter]] = {}
    for name, p in model.named_parameters():
        if not p.requires_grad:
            continue
        groups.setdefault((lr_multiplier(name, cfg, stage), p.ndim <= 1 and not cfg.decay_norms_biases), []).append(p)
    return [{"params": params, "lr": cfg.lr * mult, "weight_decay": 0.0 if no_decay else cfg.weight_decay}
            for (mult, no_decay), params in sorted(groups.items())]


def build_optimizer(model: nn.Module, cfg: TrainConfig, stage: int = 1) -> torch.optim.Optimizer:
    return torch.optim.AdamW(param_groups(model, cfg, stage), lr=cfg.lr, weight_decay=cfg.weight_decay)


def cosine_with_warmup(step: int, total: int, warmup: int, floor: float = 0.01) -> float:
    """Multiplier of the base lr: linear 0 -> 1 over `warmup` steps, then cosine down to `floor`."""
    if warmup > 0 and step < warmup:
        return (step + 1) / warmup
    span = max(1, total - warmup)
    progress = min(1.0, (step - warmup) / span)
    return floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * progress))


def build_scheduler(optimizer: torch.optim.Optimizer, total_steps: int, warmup: int,
                    floor: float = 0.01, offset: int = 0, span: int | None = None) -> torch.optim.lr_scheduler.LambdaLR:
    """A stage's schedule. Default: its own warm-up and cosine over its `total_steps`. With `span` (the
    steps of every stage, `train.one_cosine`): one warm-up and one cosine over the whole run, this stage
    starting `offset` steps into it."""
    span = total_steps if span is None else span
    warmup = min(warmup, max(0, span // 5))
    return torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: cosine_with_warmup(s + offset, span, warmup, floor))
