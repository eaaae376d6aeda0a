"""Checkpoints: written atomically, loaded safely, refused when they belong to something else.

A checkpoint holds everything needed to continue a run exactly: model, optimiser, scheduler, AMP
scaler, the RNG states of Python, numpy and torch, the sampler position, the step and stage counters
and the config. It is a plain dict of tensors and primitive containers, so that
`torch.load(path, weights_only=True)` reads it (no pickled objects from an untrusted file).
"""
from __future__ import annotations

import io
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rctad.errors import UserError
from rctad.utils.io import atomic_write_bytes, check_checkpoint_file

FORMAT_VERSION = 2  # bump when the layout of a checkpoint or the model's parameters change


def atomic_save(obj: Any, path: str | Path) -> Path:
    """torch.save to memory, then an atomic write (temp file in the same directory, rename)."""
    buf = io.BytesIO()
    torch.save(obj, buf)
    return atomic_write_bytes(path, buf.getvalue())


def rng_state() -> dict[str, Any]:
    """Python, numpy and torch RNG states as weights_only-loadable values (tensors and primitives)."""
    name, keys, pos, has_gauss, gauss = np.random.get_state()
    return {
        "python": random.getstate(),  # (version, tuple of ints, gauss_next): primitives only
        "numpy": (torch.from_numpy(keys.astype(np.int64)), int(pos), int(has_gauss), float(gauss)),
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
    }


def set_rng_state(state: dict[str, Any]) -> None:
    version, internal, gauss_next = state["python"]
    random.setstate((version, tuple(internal), gauss_next))
    keys, pos, has_gauss, gauss = state["numpy"]
    np.random.set_state(("MT19937", keys.numpy().astype(np.uint32), pos, has_gauss, gauss))
    torch.set_rng_state(state["torch"])
    set_cuda_rng_states(state["cuda"])


def set_cuda_rng_states(states: list) -> int:
    """Restore the saved per-GPU generator states onto the GPUs visible now (as many as both have):
    a resume with fewer visible GPUs than the run that saved them must not fail. Returns how many."""
    count = torch.cuda.device_count() if (states and torch.cuda.is_available()) else 0
    for index, s in enumerate(states[:count]):
        torch.cuda.set_rng_state(s, index)
    return min(len(states), count)


def load_weights_only(path: Path, what: str) -> Any:
    """torch.load(weights_only=True), its refusals as one line: a pickle that asks for any Python object
    beyond tensors and plain values is refused without running (torch's weights-only unpickler)."""
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # a truncated, foreign or crafted file: say which in one line
        if "Unsupported global" in str(err):   # a pickle asking for a class or function by name
            raise UserError(f"{what} '{path}' holds Python objects other than tensors and plain values; it was "
                            f"refused unread and nothing in it ran (rctad loads weights only: re-save it as a "
                            f"plain state_dict of tensors)") from None
        raise UserError(f"{what} '{path}' cannot be read ({type(err).__name__}); it is truncated or not a "
                        f"torch file (nothing in it ran)") from None


def load_checkpoint(path: str | Path, *, preset: str | None = None) -> dict[str, Any]:
    """Load safely; refuse a file that is missing, not ours, of another format version or preset."""
    path = check_checkpoint_file(path)
    ckpt = load_weights_only(path, "checkpoint")
    if not isinstance(ckpt, dict) or not isinstance(ckpt.get("model"), dict) or not isinstance(ckpt.get("config"), dict):
        raise UserError(f"checkpoint '{path}' is not an rctad checkpoint (no model / config mappings)")
    version = ckpt.get("format_version")
    if version != FORMAT_VERSION:
        raise UserError(f"checkpoint '{path}' has format version {version}, this code reads {FORMAT_VERSION}; retrain or use the matching rctad version")
    ckpt_preset = ckpt["config"].get("preset")
    if preset is not None and ckpt_preset != preset:
        raise UserError(f"checkpoint '{path}' is of preset '{ckpt_preset}', not '{preset}'; pass --preset {ckpt_preset}")
    return ckpt
