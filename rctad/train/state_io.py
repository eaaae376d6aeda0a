"""The model's per-stream temporal state as plain data, so a checkpoint can hold it and
`torch.load(weights_only=True)` can read it back: resuming mid-scene continues with the same RCA
buffers, tracks and planner histories, which is what makes a resumed run bit-identical.

Objects become `{"__obj__": "module:Class", "state": {...}}`; rebuilding is allowed only for classes
defined in rctad's own modules (no arbitrary code from a file), with attributes restored as saved.
"""
from __future__ import annotations

import collections
import importlib
from typing import Any

import numpy as np
import torch

_ALLOWED_PREFIX = "rctad."


def to_plain(obj: Any) -> Any:
    if obj is None or isinstance(obj, (bool, int, float, str)) or torch.is_tensor(obj):
        return obj
    if isinstance(obj, np.ndarray):
        return {"__ndarray__": torch.from_numpy(np.ascontiguousarray(obj))}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, collections.deque):
        return {"__deque__": [to_plain(v) for v in obj], "maxlen": obj.maxlen}
    if isinstance(obj, tuple):
        return {"__tuple__": [to_plain(v) for v in obj]}
    if isinstance(obj, list):
        return [to_plain(v) for v in obj]
    if isinstance(obj, dict):
        return {"__dict__": [[to_plain(k), to_plain(v)] for k, v in obj.items()]}
    if isinstance(obj, torch.nn.Module):
        raise TypeError(f"temporal state must not hold a module ({type(obj).__name__})")
    if hasattr(obj, "__dict__"):
        cls = type(obj)
        return {"__obj__": f"{cls.__module__}:{cls.__qualname__}", "state": {k: to_plain(v) for k, v in vars(obj).items()}}
    raise TypeError(f"cannot store {type(obj).__name__} in a checkpoint")


def from_plain(data: Any) -> Any:
    if isinstance(data, list):
        return [from_plain(v) for v in data]
    if not isinstance(data, dict):
        return data
    if "__ndarray__" in data:
        return data["__ndarray__"].numpy()
    if "__deque__" in data:
        return collections.deque((from_plain(v) for v in data["__deque__"]), maxlen=data["maxlen"])
    if "__tuple__" in data:
        return tuple(from_plain(v) for v in data["__tuple__"])
    if "__dict__" in data:
        return {from_plain(k): from_plain(v) for k, v in data["__dict__"]}
    if "__obj__" in data:
        module, _, name = data["__obj__"].partition(":")
        if not module.startswith(_ALLOWED_PREFIX):
            raise ValueError(f"refusing to rebuild {data['__obj__']} from a checkpoint (not an rctad class)")
        cls = importlib.import_module(module)
        for part in name.split("."):
            cls = getattr(cls, part)
        obj = object.__new__(cls)
        for k, v in data["state"].items():
            object.__setattr__(obj, k, from_plain(v))
        return obj
    raise ValueError(f"unknown entry in stored state: {sorted(data)}")


def plain_to(data: Any, device: torch.device | str) -> Any:
    """A copy of plain data (what `to_plain` returns) with every tensor on `device` (the live state is
    not touched); e.g. onto the CPU before the ranks' states are gathered into one checkpoint."""
    if torch.is_tensor(data):
        return data.to(device)
    if isinstance(data, list):
        return [plain_to(v, device) for v in data]
    if isinstance(data, dict):
        return {k: plain_to(v, device) for k, v in data.items()}
    return data
