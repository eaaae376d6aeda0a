"""Model loading and saving, in one place: what a checkpoint holds for a model, and how an evaluation
(or anything that runs a trained model) builds the model from it.

- `weights_record(...)`: the model part of every rctad checkpoint (format version, config, weights,
  stage / step counters); training adds the optimiser and stream state to it (rctad/train/loop.py), a
  shipped model keeps it alone in fp16 (rctad/shipping.py);
- `load_model_for_eval(checkpoint, overrides, device)`: the checkpoint's config with a shipped model's
  card settings and the caller's overrides applied, the model built from it and its weights loaded.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from rctad.config import config_from_dict
from rctad.errors import UserError
from rctad.runtime.checkpoint import FORMAT_VERSION


def weights_record(weights: dict, config: dict, stage: int | None, step: int | None, **more: Any) -> dict:
    """The model part of a checkpoint: {"format_version", "config", "model", "stage", "step", ...more}."""
    return {"format_version": FORMAT_VERSION, "config": config, "model": weights, "stage": stage, "step": step, **more}


def load_model_for_eval(checkpoint: Path, overrides: dict[str, Any], device: torch.device):
    """Checkpoint -> (model in eval mode, its config with the inference-time overrides applied: a shipped
    model card's `inference` keys first, then `overrides`)."""
    from rctad.model import build_model
    from rctad.runtime.checkpoint import load_checkpoint
    from rctad.zoo import inference_settings

    ckpt = load_checkpoint(checkpoint)
    trained = config_from_dict(ckpt["config"])
    cfg = trained.with_overrides({**inference_settings(checkpoint), **overrides})
    model = build_model(cfg)
    load_weights_for_variant(model, ckpt["model"], checkpoint)
    return model.to(device).eval(), cfg


def load_weights_for_variant(model, weights: dict, checkpoint: Path) -> None:
    """Load trained weights into a model whose inference-time switches may have removed modules
    (RCA off, Det&Seg head off, and with it the training-only perspective head): the removed modules' weights are the only keys allowed to be left
    over, and every weight the variant needs must be in the checkpoint."""
    own = model.state_dict()
    resized = [k for k, v in weights.items() if k in own and tuple(own[k].shape) != tuple(v.shape)]
    if resized:
        k = resized[0]
        raise UserError(f"checkpoint '{checkpoint}' was trained with other model sizes ({len(resized)} tensors differ, "
                        f"e.g. {k}: {tuple(weights[k].shape)} in the checkpoint, {tuple(own[k].shape)} here); "
                        f"drop the --set model.* / data.*_hw overrides that change the network")
    missing, unexpected = model.load_state_dict(weights, strict=False)
    removed = [name for name in ("rca", "det_seg", "perspective") if getattr(model, name, 0) is None]
    stray = [k for k in unexpected if k.split(".", 1)[0] not in removed]
    if missing or stray:
        what = f"missing {missing[:3]}" if missing else f"unexpected {stray[:3]}"
        raise UserError(f"checkpoint '{checkpoint}' does not fit this model variant ({what}); "
                        f"a switch that adds a module needs a checkpoint trained with it (`rctad ablate --retrain`)")
