"""The checkpoint / resume rules pinned (issue 21): the RNG states of Python, numpy (with a cached
Gaussian) and torch saved and restored as a round trip, each one on its own (a restore left out fails
even where nothing drew from that generator yet), through a weights-only file; the refusals of
load_checkpoint each on its own; the resume's per-rank entry and what `_restore` loads. Needs no
conftest (benchmarks/mutation.py runs it with --noconftest)."""
from __future__ import annotations

import random
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from rctad.errors import UserError
from rctad.runtime import checkpoint as C
from rctad.train import loop


def draws() -> tuple:
    return (random.random(), random.getrandbits(40), float(np.random.standard_normal()),
            int(np.random.randint(1 << 30)), torch.rand(3).tolist())


@pytest.mark.parametrize("which", ["python", "numpy", "torch", "all"])
def test_rng_round_trip_through_a_weights_only_file(tmp_path, which):
    random.seed(1)
    np.random.seed(2)
    torch.manual_seed(3)
    np.random.standard_normal(3)  # odd count: numpy caches the second Gaussian (has_gauss = 1)
    state = C.rng_state()
    assert state["numpy"][2] == 1 and state["cuda"] == []
    C.atomic_save({"rng": state}, tmp_path / "s.pt")
    expected = draws()
    # scramble only the generator under test, then restore from the file
    if which in ("python", "all"):
        random.seed(99)
    if which in ("numpy", "all"):
        np.random.seed(99)
    if which in ("torch", "all"):
        torch.manual_seed(99)
    C.set_rng_state(C.load_weights_only(tmp_path / "s.pt", "snapshot")["rng"])
    assert draws() == expected


def test_cuda_states_restore_onto_what_is_visible():
    assert C.set_cuda_rng_states([]) == 0
    if not torch.cuda.is_available():
        assert C.set_cuda_rng_states([torch.zeros(8, dtype=torch.uint8)]) == 0


def ckpt(tmp_path, **over):
    body = {"format_version": C.FORMAT_VERSION, "model": {"w": torch.zeros(1)}, "config": {"preset": "tiny"}}
    body.update(over)
    path = tmp_path / "c.pt"
    C.atomic_save(body, path)
    return path


def test_format_version_is_pinned():
    assert C.FORMAT_VERSION == 2


def test_load_checkpoint_refusals(tmp_path):
    good = ckpt(tmp_path)
    assert C.load_checkpoint(good)["config"]["preset"] == "tiny"
    assert C.load_checkpoint(good, preset="tiny")["format_version"] == C.FORMAT_VERSION
    with pytest.raises(UserError, match="preset 'tiny', not 'small'"):
        C.load_checkpoint(good, preset="small")
    with pytest.raises(UserError, match="is a folder"):
        C.load_checkpoint(tmp_path)
    with pytest.raises(UserError, match="does not exist"):
        C.load_checkpoint(tmp_path / "none.pt")
    with pytest.raises(UserError, match="format version 1, this code reads 2"):
        C.load_checkpoint(ckpt(tmp_path, format_version=1))
    for bad in ({"model": [1]}, {"config": None}):
        with pytest.raises(UserError, match="not an rctad checkpoint"):
            C.load_checkpoint(ckpt(tmp_path, **bad))
    C.atomic_save([1, 2], tmp_path / "list.pt")
    with pytest.raises(UserError, match="not an rctad checkpoint"):
        C.load_checkpoint(tmp_path / "list.pt")
    (tmp_path / "cut.pt").write_bytes(good.read_bytes()[:40])
    with pytest.raises(UserError, match="cannot be read"):
        C.load_checkpoint(tmp_path / "cut.pt")
    torch.save({"model": {}, "config": {}, "obj": SimpleNamespace(a=1)}, tmp_path / "pickle.pt")
    with pytest.raises(UserError, match="other than tensors"):
        C.load_checkpoint(tmp_path / "pickle.pt")


def test_rank_entry():
    one = {"sampler": {"world": 1, "pos": 3}, "rng": "r", "stream_state": None, "model": {}}
    assert loop.rank_entry(one, SimpleNamespace(world=1, rank=0)) == {"sampler": one["sampler"], "rng": "r",
                                                                       "stream_state": None}
    with pytest.raises(UserError, match="written by 1 rank"):
        loop.rank_entry(one, SimpleNamespace(world=2, rank=0))
    two = {"ranks": [{"rng": "a"}, {"rng": "b"}], "sampler": {"world": 2}}
    assert loop.rank_entry(two, SimpleNamespace(world=2, rank=1)) == {"rng": "b"}
    with pytest.raises(UserError, match="written by 2 rank"):
        loop.rank_entry(two, SimpleNamespace(world=1, rank=0))
    assert loop.rank_entry({"sampler": {}}, SimpleNamespace(world=1, rank=0))["rng"] is None


class Loads:
    def __init__(self):
        self.got = None

    def load_state_dict(self, d):
        self.got = d


def test_restore_loads_everything_and_the_rng():
    torch.manual_seed(5)
    state = C.rng_state()
    want = torch.rand(2).tolist()
    parts = [Loads() for _ in range(5)]  # model, optimizer, scheduler, scaler, stream
    start = {"model": "m", "optimizer": "o", "scheduler": "s", "scaler": "a"}
    torch.manual_seed(0)
    loop._restore(start, {"sampler": "p", "rng": state}, *parts)
    assert [p.got for p in parts] == ["m", "o", "s", "a", "p"] and torch.rand(2).tolist() == want
    parts = [Loads() for _ in range(5)]
    loop._restore({"model": "m"}, {"sampler": "p", "rng": state}, *parts)  # weights-only start
    assert [p.got for p in parts] == ["m", None, None, None, "p"]


def test_cuda_states_restore_as_many_as_both_have(monkeypatch):
    """Saved on 1 GPU, 2 visible: 1 restored; saved on 3, 2 visible: the first 2, onto devices 0 and 1;
    the saved list comes from get_rng_state_all only where CUDA is there."""
    calls = []
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    monkeypatch.setattr(torch.cuda, "set_rng_state", lambda s, i: calls.append((int(s[0]), i)))
    monkeypatch.setattr(torch.cuda, "get_rng_state_all", lambda: ["g0", "g1"])
    saved = [torch.tensor([10 + i], dtype=torch.uint8) for i in range(3)]
    assert C.set_cuda_rng_states(saved[:1]) == 1 and calls == [(10, 0)]
    calls.clear()
    assert C.set_cuda_rng_states(saved) == 2 and calls == [(10, 0), (11, 1)]
    assert C.rng_state()["cuda"] == ["g0", "g1"]
    calls.clear()
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)  # a count without a usable driver
    assert C.set_cuda_rng_states(saved) == 0 and calls == [] and C.rng_state()["cuda"] == []
