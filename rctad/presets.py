"""The named presets of `rctad --preset` as `{"section.key": value}` overrides of the Config defaults.

`tiny` (CPU demo and tests), `tiny-synth` / `tiny-synth-planner` (the shipped model's two pieces,
docs/shipped-model.md), `t` (RCT-AD-T: ResNet-50, 256x704) and `l` (RCT-AD-L: ResNet-101, 512x1408).
`rctad.config.build_config` applies one of them before a TOML file and `--set`. Plain data: this module
imports nothing of the toolkit (rctad.config imports it).
"""
from __future__ import annotations

from typing import Any

_TINY_SYNTH: dict[str, Any] = {
    "train.lr": 1e-3, "train.backbone_lr_mult": 1.0, "train.grad_clip": 10.0, "train.batch_size": 1,
    "loss.det_2d": 1.0, "loss.seg_pos_weight": (1.0, 1.0, 1.0, 1.0, 1.0, 100.0),
    "data.bev_hw": (100, 100), "model.feature_stride": 4,
    "train.stage1_steps": 2800, "train.stage2_steps": 400, "train.stage2_perception_lr_mult": 0.1,
    "train.time_budget_s": 6600.0,
    "train.snapshot_every": 1000,
}

# Section IV-B: AdamW, cosine, lr 1e-4, wd 1e-3 (the Config defaults), batch 8 for 50 epochs in two parts.
# The batch is the global one, spread over the ranks (1 stream per GPU on 8 GPUs); the stage steps follow
# from the epochs over the run's training split (rctad/train/plan.py). The split of the 50 epochs between
# perception pre-training and end-to-end training is not in the paper: ours is half and half.
_PAPER_RECIPE: dict[str, Any] = {
    "train.global_batch": 8, "train.stage1_epochs": 25, "train.stage2_epochs": 25,
}

PRESET_VALUES: dict[str, dict[str, Any]] = {
    # tiny: trained from scratch on 2 CPU cores (no ImageNet file here): a higher lr, the backbone at
    # the full lr, one stream per step, and a budget that ends `rctad train` within 10 minutes
    # (measured: ~1.0-1.4 s per step at 6 x 128x352 on 2 busy cores; see docs/learning-budget.md).
    "tiny": {
        "train.lr": 1e-3, "train.backbone_lr_mult": 1.0, "train.grad_clip": 10.0, "train.batch_size": 1,
        "loss.det_2d": 1.0,
        "train.stage1_steps": 320, "train.stage2_steps": 160, "train.time_budget_s": 430.0,
    },
    # tiny-synth: the recipe of the shipped `tiny-synth` model (docs/learning-budget.md): tiny on a
    # 100 x 100 BEV grid (the t preset's 1.02 m cells) that samples stride-4 image features (fp32: bf16
    # autocast, `train.amp_cpu`, pays only on CPUs with AMX / AVX512-BF16), pedestrian cells weighted in the Eq. 14 BCE, a 110-minute two-stage schedule, and stage 2
    # fine-tuning perception at a tenth of the lr (the first run's stage 2 at the full lr undid detection).
    "tiny-synth": _TINY_SYNTH,
    # tiny-synth-planner: the shipped model's second piece, run from a tiny-synth run's weights
    # (`--init-from`): 2000 more stage-2 steps (6 epochs of the embedded default's training split) with the
    # encoder and perception heads frozen (`train.stage2_perception_lr_mult=0`), so that only the planner and
    # RCA train and the frozen encoder's outputs are computed once per frame. Trained alone on frozen
    # perception, the planner needs about 10 epochs to leave the constant-velocity prior
    # (benchmarks/planner_probe.py); 400 end-to-end steps did not (docs/shipped-model.md).
    "tiny-synth-planner": {
        **_TINY_SYNTH,
        "train.stage": 2, "train.stage2_steps": 2000, "train.stage2_perception_lr_mult": 0.0,
        "train.time_budget_s": 2700.0,
    },
    "t": {
        "data.image_hw": (256, 704), "data.bev_hw": (100, 100),
        "model.backbone_depth": 50, "model.embed": 256, "model.fpn_levels": 2,
        "model.encoder_layers": 3, "model.encoder_points": 8, "model.num_queries": 900,
        "model.decoder_layers": 6, "model.num_map_queries": 100, "model.max_instances": 300,
        "data.version": "v1.0-trainval", "data.train_split": "train", "data.val_split": "val",
        **_PAPER_RECIPE,
    },
    "l": {
        "data.image_hw": (512, 1408), "data.bev_hw": (200, 200),
        "model.backbone_depth": 101, "model.embed": 256, "model.fpn_levels": 3,
        "model.encoder_layers": 6, "model.encoder_points": 8, "model.num_queries": 900,
        "model.decoder_layers": 6, "model.num_map_queries": 100, "model.max_instances": 300,
        "data.version": "v1.0-trainval", "data.train_split": "train", "data.val_split": "val",
        **_PAPER_RECIPE,
    },
}
PRESETS = tuple(PRESET_VALUES)
