"""How much memory a training run needs per rank, against what the device has free; checked before the
first step so that a run that cannot fit is refused with one line instead of being killed.

The model (docs/memory.md, measured with benchmarks/memory_per_stream.py on CPU, fp32):

    per rank = BASE + 16 B x parameters + streams x PEAK x per_stream
    per_stream = image + bev + rest        (the tensors autograd saves for backward, one stream)
      image = BYTES_PER_PIXEL[depth] x cameras x H x W                 ResNet + FPN
      bev   = layers x cells x C x (BEV_SAMPLING x Z x P x L + BEV_LAYER)  BEV layers (deformable sampling)
      rest  = REST_CELL x cells x C + REST_QUERY x queries x decoder layers x C   RCA, heads, planner, losses

16 B per parameter: fp32 weights, gradients and AdamW's two moments. PEAK covers what backward holds on
top of the saved tensors (gradients of activations, workspaces): measured on `t`. The bev and rest
coefficients are the two-point fit through the `tiny` and `t` presets' measured parts (exact at both).
With `model.activation_checkpointing` the image and BEV parts keep only their inputs and are recomputed in
backward, one region at a time: per_stream = rest + max(image, bev / layers). AMP on CUDA is not in the
model (not measured here): the fp32 figures are an upper bound there. BASE is the process before the
model's weights (interpreter, torch, data).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import torch

from rctad.errors import UserError

GIB = float(1 << 30)
# Saved bytes per input pixel of ResNet + FPN (256 channels, 2 levels), training mode, fp32, measured at
# 128 x 352 (benchmarks/memory_per_stream.py --backbones); linear in the pixels (t at 256 x 704: 1.745 GiB
# measured, 1.75 GiB by this rule).
BYTES_PER_PIXEL = {18: 463.7, 34: 665.0, 50: 1741.4, 101: 2566.7}
BEV_SAMPLING, BEV_LAYER = 6.56, 68.8     # tiny: 0.044 GiB, t: 2.744 GiB saved in the BEV layers
REST_CELL, REST_QUERY = 174.9, 1505.0    # tiny: 0.088 GiB, t: 2.352 GiB saved elsewhere
PEAK = 1.5                               # t, batch 1: (11.48 GiB peak - 1.23 GiB before backward) / 6.84 GiB saved
BASE_BYTES = {"cpu": 0.55 * GIB, "cuda": 0.5 * GIB}   # cpu: measured (t, before the step, less the weights); cuda: context, assumed
BYTES_PER_PARAMETER = 16


@dataclass(frozen=True)
class MemoryEstimate:
    per_rank: float          # bytes
    per_stream: float        # bytes
    static: float            # base + weights, gradients and AdamW moments
    streams: int

    def describe(self) -> str:
        return (f"{self.per_rank / GIB:.1f} GiB per rank ({self.streams} stream(s) x {self.per_stream / GIB:.2f} GiB "
                f"+ {self.static / GIB:.2f} GiB for the process, weights, gradients and AdamW)")


def stream_parts(cfg) -> dict[str, float]:
    """Saved-activation bytes of one stream by part (module docstring)."""
    m, d = cfg.model, cfg.data
    cells = d.bev_hw[0] * d.bev_hw[1]
    image = BYTES_PER_PIXEL[m.backbone_depth] * 6 * d.image_hw[0] * d.image_hw[1]
    samples = len(m.bev_heights) * m.encoder_points * m.fpn_levels
    bev = m.encoder_layers * cells * m.embed * (BEV_SAMPLING * samples + BEV_LAYER)
    rest = REST_CELL * cells * m.embed + REST_QUERY * m.num_queries * m.decoder_layers * m.embed
    return {"image": image, "bev": bev, "rest": rest}


def estimate(cfg, streams: int, parameters: int, device_type: str = "cpu") -> MemoryEstimate:
    parts = stream_parts(cfg)
    if cfg.model.activation_checkpointing:
        per_stream = parts["rest"] + max(parts["image"], parts["bev"] / max(1, cfg.model.encoder_layers))
    else:
        per_stream = sum(parts.values())
    per_stream *= PEAK
    static = BASE_BYTES.get(device_type, BASE_BYTES["cpu"]) + BYTES_PER_PARAMETER * parameters
    return MemoryEstimate(static + streams * per_stream, per_stream, static, streams)


def free_bytes(device: torch.device) -> tuple[float, str]:
    """(bytes this rank may use, what was asked): CUDA free memory of the device, or on CPU the kernel's
    MemAvailable shared by the ranks of this host (LOCAL_WORLD_SIZE under torchrun)."""
    if device.type == "cuda":
        return float(torch.cuda.mem_get_info(device)[0]), f"free on {device}"
    local = max(1, int(os.environ.get("LOCAL_WORLD_SIZE", "1")))
    available = _mem_available()
    where = "available RAM" + (f" / {local} ranks on this host" if local > 1 else "")
    return available / local, where


def _mem_available() -> float:
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024
    except OSError:
        pass
    return float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))


def check_fits(est: MemoryEstimate, free: float, where: str) -> None:
    """One line and exit 2 (UserError) when the estimate exceeds what is free."""
    if est.per_rank <= free:
        return
    raise UserError(f"this run needs about {est.describe()}, but {free / GIB:.1f} GiB is free ({where}); lower "
                    f"train.global_batch (or train.batch_size: streams per rank), set model.activation_checkpointing=true, "
                    f"train on more ranks, or skip this check with train.memory_check=false")
