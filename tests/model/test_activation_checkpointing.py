"""`model.activation_checkpointing` recomputes the backbone and BEV layers in backward: the same loss and
gradients as without it (it trades time for memory, docs/memory.md), and nothing changes in eval."""
from __future__ import annotations

import torch

from conftest import small_overrides
from rctad.config import build_config, parse_sets
from rctad.model import build_model
from rctad.pipeline import build_train_stream


def _grads(cfg, batch):
    torch.manual_seed(0)
    model = build_model(cfg)
    model.set_stage(2)
    model.train()
    saved = []
    with torch.autograd.graph.saved_tensors_hooks(lambda t: saved.append(t.numel()) or t, lambda t: t):
        out, _ = model(batch, model.init_state(1))
        loss = model.loss(out, batch, 2)["total"]
    loss.backward()
    return float(loss.detach()), {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}, sum(saved)


def test_checkpointing_keeps_the_loss_and_gradients(small_dataroot):
    base = build_config("tiny", overrides=parse_sets(small_overrides(small_dataroot, ["train.batch_size=1"])))
    batch = next(build_train_stream(base, small_dataroot))
    loss_a, grads_a, saved_a = _grads(base, batch)
    loss_b, grads_b, saved_b = _grads(base.with_overrides({"model.activation_checkpointing": True}), batch)
    assert saved_b < 0.7 * saved_a                     # the backbone and BEV layers kept only their inputs
    assert abs(loss_a - loss_b) < 1e-5 * max(1.0, abs(loss_a))
    assert grads_a.keys() == grads_b.keys() and any(n.startswith("encoder.backbone") for n in grads_a)
    for name, g in grads_a.items():
        assert torch.allclose(g, grads_b[name], atol=1e-5, rtol=1e-4), name
