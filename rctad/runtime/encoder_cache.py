"""Reuse of the BEV encoder's outputs across the evaluations of one process.

Eq. 1 (backbone, FPN and BEV encoder) is a pure function of the six images and the camera geometry
for given weights; RCA (Eq. 2-8), the heads and the planner all come after it. A corruption grid, its
RCA-off twin and the ablations evaluate the same frames many times: every clean frame once per
condition and variant, every corrupted frame once per variant (the corruption schedules are seeded, so
the images are the same bytes). With a cache active, the encoder runs once per distinct input and its
output is looked up after. Keys: a digest of the encoder's weights and buffers, and of the input
tensors' bytes; values are what `encode` returned, so on the CPU (deterministic kernels) every metric
is bit-identical to an uncached run (tests/runtime/test_encoder_cache.py). Eval mode under `no_grad` only.

    with shared_encoder_outputs():     # e.g. around a grid, its RCA-off twin and the ablations
        evaluate_grid(...); run_ablation(...)
"""
from __future__ import annotations

import contextlib
import hashlib
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Iterator

import torch

DEFAULT_MAX_BYTES = 3 << 30   # about 1000 frames of the tiny-synth model's BEV and FPN outputs


def tensor_digest(*tensors: torch.Tensor) -> str:
    """sha1 over dtype, shape and bytes of each tensor, in order."""
    h = hashlib.sha1()
    for t in tensors:
        t = t.detach().cpu().contiguous()
        h.update(f"{t.dtype}{tuple(t.shape)}".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")   # 0-dim too
    return h.hexdigest()


def weights_digest(module: torch.nn.Module) -> str:
    """sha1 over the module's structure and every parameter and buffer (non-persistent ones too: the
    BEV reference points): two loads of one checkpoint agree, any other weights or grid do not."""
    h = hashlib.sha1(repr(module).encode())
    for name, t in [*module.named_parameters(), *module.named_buffers()]:
        h.update(name.encode())
        h.update(tensor_digest(t).encode())
    return h.hexdigest()


def _nbytes(value) -> int:
    if torch.is_tensor(value):
        return value.numel() * value.element_size()
    if isinstance(value, (list, tuple)):
        return sum(_nbytes(v) for v in value)
    return 0


@dataclass
class EncoderCache:
    max_bytes: int = DEFAULT_MAX_BYTES
    hits: int = 0
    misses: int = 0
    bytes: int = 0
    _store: OrderedDict = field(default_factory=OrderedDict)
    _weights: dict = field(default_factory=dict)   # id(encoder) -> (encoder, digest)

    def encode(self, encoder, images: torch.Tensor, intrinsics: torch.Tensor, cam_to_ego: torch.Tensor):
        """`encoder.encode(images, intrinsics, cam_to_ego)`, computed once per distinct input."""
        if encoder.training or torch.is_grad_enabled():
            return encoder.encode(images, intrinsics, cam_to_ego)
        key = (self._weights_key(encoder), tensor_digest(images, intrinsics, cam_to_ego))
        if key in self._store:
            self.hits += 1
            self._store.move_to_end(key)
            return self._store[key]
        self.misses += 1
        value = encoder.encode(images, intrinsics, cam_to_ego)
        self._store[key] = value
        self.bytes += _nbytes(value)
        while self.bytes > self.max_bytes and len(self._store) > 1:
            _, old = self._store.popitem(last=False)
            self.bytes -= _nbytes(old)
        return value

    def _weights_key(self, encoder) -> str:
        held = self._weights.get(id(encoder))
        if held is None or held[0] is not encoder:   # ids are reused after a model is freed
            held = (encoder, weights_digest(encoder))
            self._weights[id(encoder)] = held
        return held[1]

    def release(self, encoder) -> None:
        """Forget the weights digest of an encoder that is done (its outputs stay cached)."""
        self._weights.pop(id(encoder), None)


_ACTIVE: list[EncoderCache] = []


def active_cache() -> EncoderCache | None:
    return _ACTIVE[-1] if _ACTIVE else None


@contextlib.contextmanager
def shared_encoder_outputs(max_bytes: int = DEFAULT_MAX_BYTES) -> Iterator[EncoderCache]:
    """Evaluations inside share one cache; nested uses join the outer one."""
    if _ACTIVE:
        yield _ACTIVE[-1]
        return
    cache = EncoderCache(max_bytes=max_bytes)
    _ACTIVE.append(cache)
    try:
        yield cache
    finally:
        _ACTIVE.pop()
