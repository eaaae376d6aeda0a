"""Temporal Trajectory Planner (Section III-C, Eq. 9-12): small random tensors."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _model_batches import tiny_cfg  # noqa: E402

from rctad.model.planner import GraphAttention, PlannerSlot, TemporalEncoder, TemporalTrajectoryPlanner
from rctad.model.planning_loss import motion_state_labels, trajectory_loss, winner_mode
from rctad.model.params import loss_params, planner_params


def test_windowed_lstm_equals_lstm_over_the_whole_stream():
    torch.manual_seed(0)
    enc = TemporalEncoder(dim=8, history=3)
    xs = torch.randn(7, 2, 8)                          # 7 frames, 2 modes
    seq, outs = None, []
    for t in range(7):
        h, (seq,) = enc(xs[t][None], [seq])
        outs.append(h[0])
        assert len(seq.window) <= 2                    # history 3 = 2 stored + the current input
    full, _ = enc.lstm(xs.transpose(0, 1))             # (2 modes, 7, 8) from a zero state
    assert torch.allclose(torch.stack(outs), full.transpose(0, 1), atol=1e-5)


def test_lstm_state_per_sequence_never_mixes():
    torch.manual_seed(0)
    enc = TemporalEncoder(dim=8, history=6)
    a, b = torch.randn(4, 1, 8), torch.randn(4, 1, 8)
    sa = sb = None
    alone = None
    for t in range(4):
        h, (sa, sb) = enc(torch.stack([a[t], b[t]]), [sa, sb])
        ha, (alone,) = enc(a[t][None], [alone])
        assert torch.allclose(h[0], ha[0], atol=1e-6)


def test_graph_attention_ignores_masked_keys():
    torch.manual_seed(0)
    layer = GraphAttention(16, 4, scale=10.0).eval()
    q, q_xy = torch.randn(1, 3, 16), torch.randn(1, 3, 2)
    kv, kv_xy = torch.randn(1, 4, 16), torch.randn(1, 4, 2)
    mask = torch.tensor([[True, True, False, True]])
    out = layer(q, q_xy, kv, kv_xy, mask)
    kv2 = kv.clone()
    kv2[0, 2] = 100.0
    assert torch.allclose(out, layer(q, q_xy, kv2, kv_xy, mask), atol=1e-6)
    assert not torch.allclose(out, layer(q, q_xy, kv2, kv_xy, torch.ones_like(mask)))


def test_motion_state_rule():
    dt, t = 0.5, 6
    k = torch.arange(1, t + 1, dtype=torch.float32)
    stopped = torch.zeros(t, 2)
    cruise = torch.stack([5.0 * dt * k, torch.zeros(t)], -1)
    accel = torch.stack([0.5 * 2.0 * (dt * k) ** 2 + 2.0 * dt * k, torch.zeros(t)], -1)   # a = 2 m/s^2
    brake = torch.stack([8.0 * dt * k - 0.5 * 2.0 * (dt * k) ** 2, torch.zeros(t)], -1)
    labels = motion_state_labels(torch.stack([stopped, cruise, accel, brake]), torch.ones(4, t, dtype=torch.bool))
    assert labels.tolist() == [0, 1, 2, 2]
    one = torch.zeros(1, t, dtype=torch.bool)
    one[0, 0] = True
    assert motion_state_labels(cruise[None], one).tolist() == [-1]


def test_eq12_winner_take_all():
    gt = torch.stack([torch.arange(1, 7).float(), torch.zeros(6)], -1)[None]           # (1, 6, 2)
    traj = torch.stack([gt[0] + 3.0, gt[0] + 0.1, gt[0] - 2.0])[None].requires_grad_(True)  # (1, 3, 6, 2)
    mask = torch.ones(1, 6, dtype=torch.bool)
    assert winner_mode(traj, gt, mask).tolist() == [1]
    logits = torch.zeros(1, 3, requires_grad=True)
    states = torch.zeros(1, 3, 3, requires_grad=True)
    loss = trajectory_loss(logits, traj, states, gt, mask, 0.5, 1.0, 0.2, 3)
    assert loss["reg"].item() == pytest.approx(0.1, abs=1e-6)        # only the winner: 0.1 on x and on y
    assert loss["cls"].item() == pytest.approx(torch.log(torch.tensor(3.0)).item(), abs=1e-6)
    loss["total"].backward()
    assert traj.grad[0, 0].abs().sum() == 0 and traj.grad[0, 1].abs().sum() > 0


def _planner_inputs(cfg, b=2, q=5, seed=0):
    g = torch.Generator().manual_seed(seed)
    c, (hb, wb) = cfg.model.embed, cfg.data.bev_hw
    agents = {"feats": torch.randn(b, q, c, generator=g), "boxes": torch.randn(b, q, 9, generator=g) * 5,
              "valid": torch.ones(b, q, dtype=torch.bool), "ids": torch.arange(q).expand(b, q).clone(),
              "scores": torch.rand(b, q, generator=g)}
    m = cfg.model.num_map_queries
    map_out = {"map_feats": torch.randn(b, m, c, generator=g), "map_points": torch.randn(b, m, 20, 2, generator=g)}
    return (torch.randn(b, c, hb, wb, generator=g), torch.randn(b, 3, 2, generator=g),
            torch.ones(b, 3, dtype=torch.bool), agents, map_out)


def test_planner_shapes_and_history_state():
    cfg = tiny_cfg()
    torch.manual_seed(0)
    planner = TemporalTrajectoryPlanner(planner_params(cfg)).eval()
    bev, hist, hmask, agents, map_out = _planner_inputs(cfg)
    slots = [PlannerSlot(), PlannerSlot()]
    out = planner(bev, hist, hmask, slots, agents, map_out)
    assert out["plan"].shape == (2, 3, cfg.data.plan_steps, 2)
    assert out["motion"].shape == (2, 5, cfg.model.motion_modes, cfg.data.motion_steps, 2)
    assert torch.allclose(out["motion_scores"].sum(-1), torch.ones(2, 5))
    assert set(slots[0].agents) == set(range(5)) and slots[0].ego is not None
    again = planner(bev, hist, hmask, slots, agents, map_out)            # the same frame, now with history
    assert not torch.allclose(again["plan"], out["plan"])
    slots[0].reset()
    fresh = planner(bev, hist, hmask, [slots[0], PlannerSlot()], agents, map_out)
    assert torch.allclose(fresh["plan"][0], out["plan"][0], atol=1e-5)   # reset = a new scene


def test_temporal_lstm_off_uses_the_current_frame_only():
    cfg = tiny_cfg(**{"planner.temporal_lstm": False})
    torch.manual_seed(0)
    planner = TemporalTrajectoryPlanner(planner_params(cfg)).eval()
    assert not any(isinstance(m, torch.nn.LSTM) for m in planner.modules())
    bev, hist, hmask, agents, map_out = _planner_inputs(cfg)
    slots = [PlannerSlot(), PlannerSlot()]
    first = planner(bev, hist, hmask, slots, agents, map_out)
    second = planner(bev, hist, hmask, slots, agents, map_out)
    assert torch.allclose(first["plan"], second["plan"]) and slots[0].ego is None


def test_planner_off_decodes_without_eq9_eq10():
    cfg = tiny_cfg(**{"planner.enabled": False})
    planner = TemporalTrajectoryPlanner(planner_params(cfg))
    names = {n.split(".")[0] for n, _ in planner.named_parameters()}
    assert not names & {"agent_temporal", "ego_temporal", "gnn", "agent_proj", "map_enc"}
    bev, hist, hmask, agents, map_out = _planner_inputs(cfg)
    out = planner(bev, hist, hmask, [PlannerSlot(), PlannerSlot()], agents, map_out)
    assert out["plan"].shape[1] == 3 and "motion" in out


def test_planner_without_agents_uses_map_and_bev():
    cfg = tiny_cfg()
    planner = TemporalTrajectoryPlanner(planner_params(cfg)).eval()
    bev, hist, hmask, _, map_out = _planner_inputs(cfg)
    out = planner(bev, hist, hmask, [PlannerSlot(), PlannerSlot()], None, map_out)
    assert "motion" not in out and torch.isfinite(out["plan"]).all()
    map2 = dict(map_out, map_feats=map_out["map_feats"] + 1.0)
    out2 = planner(bev, hist, hmask, [PlannerSlot(), PlannerSlot()], None, map2)
    assert not torch.allclose(out["plan"], out2["plan"])


def test_constant_velocity_prior_is_the_evaluation_baseline():
    import numpy as np
    from rctad.evaluation.planning import constant_velocity_plan
    from rctad.model.planner.planner import constant_velocity_prior
    hist = torch.tensor([[[-3.1, 0.2], [-2.0, 0.1], [-0.9, 0.05]], [[0.0, 0.0], [0.0, 0.0], [-1.0, 0.0]]])
    mask = torch.tensor([[True, True, True], [False, False, False]])
    prior = constant_velocity_prior(hist, mask, 6)
    for b in range(2):
        ref = constant_velocity_plan(hist[b].numpy(), mask[b].numpy(), 6)
        assert np.allclose(prior[b].numpy(), ref, atol=1e-6)


def test_untrained_planner_starts_near_constant_velocity():
    """With planner.cv_prior the residual heads start small: every plan lies within 1 m of the prior."""
    from rctad.model.planner.planner import constant_velocity_prior
    torch.manual_seed(0)
    cfg = tiny_cfg()
    planner = TemporalTrajectoryPlanner(planner_params(cfg)).eval()
    hist = torch.tensor([[[-6.0, 0.0], [-4.0, 0.0], [-2.0, 0.0]]])
    mask = torch.ones(1, 3, dtype=torch.bool)
    bev = torch.randn(1, cfg.model.embed, *cfg.data.bev_hw)
    with torch.no_grad():
        out = planner(bev, hist, mask, [PlannerSlot()], None, None)
    prior = constant_velocity_prior(hist, mask, cfg.data.plan_steps)
    assert (out["plan_all"] - prior[:, None, None]).norm(dim=-1).max() < 1.0
    off = TemporalTrajectoryPlanner(planner_params(tiny_cfg(**{"planner.cv_prior": False}))).eval()
    with torch.no_grad():
        absolute = off(bev, hist, mask, [PlannerSlot()], None, None)["plan_all"]
    assert (absolute - prior[:, None, None]).norm(dim=-1).max() > 3.0   # 12 m ahead at 3 s, plans near 0


def _turn_batch(cfg, b: int, g: torch.Generator, q: int = 20):
    """Frames at a random speed whose GT future bends right (command 0), left (1) or runs straight (2);
    around them 20 agents and the map with random features: what the ego plan must see through."""
    inputs = _planner_inputs(cfg, b=b, q=q, seed=int(torch.randint(0, 10**6, (1,), generator=g)))
    bev, _, hmask, agents, map_out = inputs
    speed = 2.0 + 3.0 * torch.rand(b, 1, 1, generator=g)                      # metres per 0.5 s step
    k = torch.arange(-3, 0, dtype=torch.float32).view(1, 3, 1)
    hist = torch.cat([k, torch.zeros_like(k)], -1) * speed                    # (b, 3, 2) straight, behind
    command = torch.randint(0, 3, (b,), generator=g)
    steps = torch.arange(1, cfg.data.plan_steps + 1, dtype=torch.float32)
    lateral = torch.tensor([-0.25, 0.25, 0.0])[command][:, None] * steps ** 2  # (b, T) right is -y
    future = torch.stack([speed[:, 0] * steps, lateral], -1)                  # (b, T, 2)
    batch = {"valid": torch.ones(b, dtype=torch.bool), "command": command, "ego_future": future,
             "ego_future_mask": torch.ones(b, cfg.data.plan_steps, dtype=torch.bool)}
    return (bev, hist, hmask, agents, map_out), batch


def test_ego_plan_learns_command_dependent_turns_among_agents():
    """Eq. 9-12 trained on their own for 60 steps: turns 9 m off the constant-velocity line at 3 s are
    learned through the interaction layers, the command reaching Eq. 11 via its mode embeddings.
    This guards learnability only: with `planner.gnn_residual=False` this small toy is learned too; the
    failure the residual fixes shows on real perception features (benchmarks/planner_probe.py)."""
    from rctad.model.planner.planner import constant_velocity_prior
    from rctad.model.planning_loss import planning_loss
    torch.manual_seed(0)
    cfg = tiny_cfg()
    planner = TemporalTrajectoryPlanner(planner_params(cfg))
    opt = torch.optim.AdamW(planner.parameters(), lr=3e-3)
    g = torch.Generator().manual_seed(1)
    for _ in range(60):
        inputs, batch = _turn_batch(cfg, 8, g)
        out = planner(*inputs[:3], [PlannerSlot() for _ in range(8)], *inputs[3:])
        loss = planning_loss(out, batch, loss_params(cfg))["total"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    planner.eval()
    inputs, batch = _turn_batch(cfg, 64, g)
    with torch.no_grad():
        out = planner(*inputs[:3], [PlannerSlot() for _ in range(64)], *inputs[3:])
    chosen = out["plan"][torch.arange(64), batch["command"]]                   # (64, T, 2)
    ade = (chosen - batch["ego_future"]).norm(dim=-1).mean(-1)
    cv = (constant_velocity_prior(inputs[1], inputs[2], cfg.data.plan_steps) - batch["ego_future"]).norm(dim=-1).mean(-1)
    turns = batch["command"] < 2
    assert float(cv[turns].mean()) > 3.0                                       # the prior misses the turns
    assert float(ade[turns].mean()) < 0.4 * float(cv[turns].mean())


def test_gnn_residual_switch_keeps_the_parameters_and_changes_eq10():
    """planner.gnn_residual=False is Eq. 10 as printed (Z = GNN(H)); the same weights load either way."""
    torch.manual_seed(0)
    on = TemporalTrajectoryPlanner(planner_params(tiny_cfg())).eval()
    off = TemporalTrajectoryPlanner(planner_params(tiny_cfg(**{"planner.gnn_residual": False}))).eval()
    off.load_state_dict(on.state_dict())
    inputs = _planner_inputs(tiny_cfg())
    with torch.no_grad():
        a = on(*inputs[:3], [PlannerSlot(), PlannerSlot()], *inputs[3:])
        b = off(*inputs[:3], [PlannerSlot(), PlannerSlot()], *inputs[3:])
    assert not torch.allclose(a["plan_all"], b["plan_all"]) and not torch.allclose(a["motion"], b["motion"])


def _plans_for(cfg, hist, seed=0):
    torch.manual_seed(seed)
    planner = TemporalTrajectoryPlanner(planner_params(cfg)).eval()
    bev, _, hmask, agents, map_out = _planner_inputs(cfg)
    return planner(bev, hist, hmask, [PlannerSlot(), PlannerSlot()], agents, map_out)["plan"]


def test_ego_status_switch_decides_what_the_planner_reads():
    """planner.ego_status: none plans the same whatever the past ego positions; velocity reads only the
    last one; history (the default) reads all three."""
    g = torch.Generator().manual_seed(3)
    hist = torch.randn(2, 3, 2, generator=g)
    older_changed = hist.clone()
    older_changed[:, :-1] += 5.0
    all_changed = hist + 5.0
    none = tiny_cfg(**{"planner.ego_status": "none", "planner.cv_prior": False})
    assert torch.allclose(_plans_for(none, hist), _plans_for(none, all_changed))
    velocity = tiny_cfg(**{"planner.ego_status": "velocity"})
    assert torch.allclose(_plans_for(velocity, hist), _plans_for(velocity, older_changed))
    assert not torch.allclose(_plans_for(velocity, hist), _plans_for(velocity, all_changed))
    history = tiny_cfg()
    assert not torch.allclose(_plans_for(history, hist), _plans_for(history, older_changed))


def test_ego_status_none_with_the_constant_velocity_prior_is_refused():
    from rctad.config import ConfigError
    with pytest.raises(ConfigError, match="cv_prior=false"):
        tiny_cfg(**{"planner.ego_status": "none"})
    with pytest.raises(ConfigError, match="planner.ego_status must be one of"):
        tiny_cfg(**{"planner.ego_status": "can-bus"})


def test_the_agent_set_reads_confident_detections_and_starts_silent():
    """planner.agent_set: an untrained encoder adds nothing (zero last layer); once it carries weight,
    moving a confident detection moves the ego plan, and the set ignores a detection scored 0."""
    import dataclasses
    cfg = tiny_cfg()
    p = dataclasses.replace(planner_params(cfg), agent_set=True)
    torch.manual_seed(0)
    planner = TemporalTrajectoryPlanner(p).eval()
    bev, hist, hmask, agents, map_out = _planner_inputs(cfg, b=1)
    plain = TemporalTrajectoryPlanner(dataclasses.replace(p, agent_set=False)).eval()
    plain.load_state_dict({k: v for k, v in planner.state_dict().items() if not k.startswith("agent_set.")})
    plan = lambda m, a: m(bev, hist, hmask, [PlannerSlot()], a, map_out)["plan"]   # noqa: E731
    assert torch.allclose(plan(planner, agents), plan(plain, agents))
    torch.nn.init.normal_(planner.agent_set.enc[-1].weight)
    moved = dict(agents, boxes=agents["boxes"].clone())
    top = int(agents["scores"][0].argmax())
    moved["boxes"][0, top, :2] += 8.0
    assert not torch.allclose(plan(planner, agents), plan(planner, moved))
    scores = agents["scores"].clone()
    scores[0, top] = 0.0                                     # the same box, not detected: the set ignores it
    enc = planner.agent_set
    assert torch.allclose(enc(agents["boxes"], scores), enc(moved["boxes"], scores))
    assert not torch.allclose(enc(agents["boxes"], agents["scores"]), enc(moved["boxes"], agents["scores"]))
