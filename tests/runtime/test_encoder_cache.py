"""The shared encoder cache (rctad/runtime/encoder_cache.py): a grid and its RCA-off twin computed
with it score exactly what uncached runs score, and the cache is really hit; training never uses it."""
import dataclasses
import json

import pytest
import torch

from rctad.runtime.encoder_cache import EncoderCache, shared_encoder_outputs, weights_digest
from rctad.evaluation.grid import evaluate_grid
from rctad.evaluation.grid_spec import GridSpec
from rctad.evaluation.request import EvalRequest
from rctad.evaluation.runner import evaluate


def _scores(metrics: dict) -> dict:
    rel = metrics["reliability"]
    return {"NDS": metrics["detection"]["NDS"], "mIoU": metrics["segmentation"]["mIoU"],
            "L2": metrics["planning"]["L2"]["avg"], "mean_R": rel.get("mean_R")}


def test_cached_grid_equals_uncached_runs(small_checkpoint, small_dataroot, tmp_path):
    spec = GridSpec(corrupt="motion_blur", severities=(3,), frames="bursts:2:4")
    base = EvalRequest(checkpoint=small_checkpoint, out=tmp_path / "grid", device="cpu")
    with shared_encoder_outputs() as cache:
        evaluate_grid(base, spec)
        first_misses = cache.misses
        evaluate_grid(dataclasses.replace(base, out=tmp_path / "grid_off", overrides={"rca.enabled": False}), spec)
    # the RCA-off twin sees the same frames: no new encoder work; the clean frames recur in the grid
    assert cache.misses == first_misses and cache.hits >= cache.misses
    for sub, overrides in (("grid", {}), ("grid_off", {"rca.enabled": False})):
        for tag, corruption in (("clean", None), ("motion_blur-s3", spec.schedule("motion_blur", 3, 0))):
            alone = evaluate(dataclasses.replace(base, out=tmp_path / "alone" / sub / tag, overrides=overrides,
                                                 corruption=corruption))
            cached = json.loads((tmp_path / sub / tag / "metrics.json").read_text())
            assert _scores(cached) == _scores(alone), (sub, tag)


def test_keys_separate_weights_and_inputs_and_training_bypasses():
    torch.manual_seed(0)

    class Enc(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.w = torch.nn.Parameter(torch.randn(3))
            self.calls = 0

        def encode(self, images, intrinsics, cam_to_ego):
            self.calls += 1
            return images.sum() * self.w, []

    cache, a, b = EncoderCache(), Enc().eval(), Enc().eval()
    x, k, e = torch.ones(1, 2, 3), torch.eye(3), torch.eye(4)
    with torch.no_grad():
        first = cache.encode(a, x, k, e)
        assert torch.equal(cache.encode(a, x, k, e)[0], first[0]) and a.calls == 1
        cache.encode(b, x, k, e)                 # other weights: computed
        cache.encode(a, x + 1, k, e)             # other images: computed
    assert (a.calls, b.calls, cache.hits, cache.misses) == (2, 1, 1, 3)
    assert weights_digest(a) != weights_digest(b)
    a.train()
    with torch.no_grad():
        cache.encode(a, x, k, e)
    assert a.calls == 3                          # training mode never reads the cache


def test_cache_evicts_oldest_over_its_byte_limit():
    class Enc(torch.nn.Module):
        def encode(self, images, intrinsics, cam_to_ego):
            return torch.zeros(256), []          # 1 KiB each

    cache, enc = EncoderCache(max_bytes=3 * 1024), Enc().eval()
    with torch.no_grad():
        for i in range(5):
            cache.encode(enc, torch.full((1,), float(i)), torch.eye(3), torch.eye(4))
    assert cache.bytes <= 3 * 1024 and len(cache._store) == 3
