"""The RCT-AD model: BEV encoder (Eq. 1), RCA (Eq. 2-8, Algorithm 1), Detection and Segmentation Head
(Eq. 13-14), vector map head, Temporal Trajectory Planner (Eq. 9-12) and the joint loss (Eq. 15).

`build(cfg)` is the one place that reads a Config for the model (params.py); the modules take their
own frozen params objects."""
from __future__ import annotations

from rctad.config import Config, build_config
from rctad.model.params import ModelParams, model_params
from rctad.model.rctad import RCTAD
from rctad.model.state import SlotState, StreamState, init_state


def build(cfg_or_preset: Config | str = "tiny") -> RCTAD:
    """RCTAD for a Config, or for a preset name ('tiny', 't', 'l') with its defaults."""
    cfg = build_config(cfg_or_preset) if isinstance(cfg_or_preset, str) else cfg_or_preset
    return RCTAD(model_params(cfg))


build_model = build   # the name the rest of the toolkit imports


__all__ = ["RCTAD", "build", "build_model", "ModelParams", "model_params", "StreamState", "SlotState",
           "init_state"]
