"""Which autocast dtype a device computes natively (training AMP, `rctad bench --precision amp`).

`torch.cuda.is_bf16_supported()` also answers True where bf16 is only emulated (V100, T4: compute
capability < 8.0, no bf16 tensor cores), which makes AMP there slower than fp32 and never takes the
fp16 + GradScaler path. bf16 is chosen only where the GPU has it natively (Ampere and later), fp16
otherwise. On the CPU autocast is bf16 (train.amp_cpu).
"""
from __future__ import annotations

import torch

NATIVE_BF16_CAPABILITY = (8, 0)   # Ampere: the first CUDA architecture with bf16 tensor cores


def native_bf16(device: torch.device | str) -> bool:
    device = torch.device(device)
    if device.type != "cuda":
        return device.type == "cpu"
    return tuple(torch.cuda.get_device_capability(device)) >= NATIVE_BF16_CAPABILITY


def autocast_dtype(device: torch.device | str) -> torch.dtype:
    """bf16 where native (CPU, CUDA capability >= 8.0), else fp16 (needs a GradScaler in training)."""
    return torch.bfloat16 if native_bf16(device) else torch.float16


def precision_name(dtype: torch.dtype | None) -> str:
    """fp32 (no autocast), bf16 or fp16: the label `rctad bench` records and Table X prints."""
    return {None: "fp32", torch.float32: "fp32", torch.bfloat16: "bf16", torch.float16: "fp16"}[dtype]
