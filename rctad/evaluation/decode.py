"""How an evaluation reads predictions off the model's outputs: the `[decode]` settings of a run's config
(not the model's: no model module reads them), which a shipped model's card sets to its calibrations.

    settings = DecodeSettings.from_config(cfg)     # the one reader of cfg.decode
    decode_sample(out, batch, b, frame, settings)  # rctad/evaluation/outputs.py
"""
from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class DecodeSettings:
    det_nms_radii: tuple[float, ...] = ()     # class-wise circle NMS radii (m); empty: none (nms.py)
    seg_thresholds: tuple[float, ...] = ()    # BEV mask cuts per class; empty: 0.5 (seg_threshold.py)

    @classmethod
    def from_config(cls, cfg) -> "DecodeSettings":
        return cls(tuple(cfg.decode.det_nms_radii), tuple(cfg.decode.seg_thresholds))

    def to_dict(self) -> dict:
        return {k: list(v) for k, v in asdict(self).items()}
