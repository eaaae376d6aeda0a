"""Temporal Trajectory Planner (Section III-C): Eq. 9 -> Eq. 10 -> Eq. 11 for agents and the ego.

Nodes and their per-mode inputs Q_t^m (frame t):
- agent q (a detection/track query): query feature + box encoding (x, y, sin, cos, vx, vy) + mode
  embedding, 6 modes; its Eq. 9 history is keyed by the tracker's id (motion history 6 frames);
  queries without an id start a fresh sequence.
- ego: a learned token + the encoding of the past ego positions (`ego_history`, an input; GT future
  ego status never is) + the BEV around the ego and the whole BEV (pooled), + one mode embedding per
  (command, mode), 3 x plan_modes modes; history = planning history 3 frames.
Ego trajectories are residuals on a constant-velocity extrapolation of the same ego history
(`constant_velocity_prior`, the rule of the evaluation's baseline), so an untrained planner starts at
that baseline and learning only has to explain the deviation (`planner.cv_prior=False`: absolute).
`planner.ego_status` says what the planner reads of those past positions (`visible_ego_status`):
history (the last 3, default), velocity (the last one), none (the paper's Eq. 9-10: no ego status;
it needs `cv_prior=False`, which would read them).
`planner.agent_set` (ours) adds to the ego node the K most confident detections' boxes as a set
(rctad/model/planner/agent_set.py).
Eq. 10 is wrapped in a residual, Z = H + GNN(H) (`planner.gnn_residual`, default on; off: Z = GNN(H) as
the paper writes it). Without it the post-LayerNorm graph layers drown each node's own Eq. 9 encoding
(command, speed) in the attention over ~100 agent queries and the map: trained alone on frozen
perception (benchmarks/planner_probe.py), the ego plans stayed worse than the constant-velocity prior
(val ADE 2.34 m vs 2.07 m after 4 epochs; 1.76 m with the residual, 1.23 m after 10 epochs).
Switches: `planner.temporal_lstm=False` replaces Eq. 9 by a linear projection of the current input;
`planner.enabled=False` removes Eq. 9 and Eq. 10 (the Eq. 11 heads decode the inputs directly);
no agents (Detection and Segmentation Head off) -> the ego reasons over the map and the BEV only.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from rctad.config import COMMANDS
from rctad.model.params import PlannerParams
from rctad.model.planner.agent_set import AgentSetEncoder
from rctad.model.planner.gnn import InteractionGNN
from rctad.model.planner.heads import TrajectoryHeads
from rctad.model.planner.temporal import Sequence, TemporalEncoder

NUM_COMMANDS = len(COMMANDS)


@dataclass
class PlannerSlot:
    """The planner's state for one stream slot: Eq. 9 sequences of the tracked agents and of the ego."""

    agents: dict[int, Sequence] = field(default_factory=dict)
    ego: Sequence | None = None

    def reset(self) -> None:
        self.agents, self.ego = {}, None


def constant_velocity_prior(ego_history: torch.Tensor, ego_mask: torch.Tensor, steps: int) -> torch.Tensor:
    """(B, Tp, 2) past ego positions in the current ego frame (oldest first), (B, Tp) bool -> (B, steps, 2):
    the last observed 0.5 s displacement repeated (zero where the previous frame is missing)."""
    velocity = -ego_history[:, -1].float() * ego_mask[:, -1].float().unsqueeze(-1)   # (B, 2) per step
    k = torch.arange(1, steps + 1, device=ego_history.device, dtype=velocity.dtype)
    return velocity[:, None, :] * k[None, :, None]


def visible_ego_status(ego_history: torch.Tensor, ego_mask: torch.Tensor, mode: str):
    """What the planner may read of the past ego positions (`planner.ego_status`): (B, Tp, 2), (B, Tp) ->
    the same shapes. history: all Tp; velocity: the last one only (the last 0.5 s displacement); none:
    nothing (zeros, mask False), the paper's Eq. 9-10 inputs (BEV, agents, map)."""
    if mode == "history":
        return ego_history, ego_mask
    keep = torch.zeros_like(ego_mask)
    if mode == "velocity":
        keep[:, -1] = True
    mask = ego_mask & keep
    return ego_history * mask.unsqueeze(-1).to(ego_history.dtype), mask


def _mlp(i: int, o: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(i, o), nn.ReLU(inplace=True), nn.Linear(o, o))


class TemporalTrajectoryPlanner(nn.Module):
    def __init__(self, p: PlannerParams):
        super().__init__()
        self.p = p
        d = p.embed
        self.range = p.bev_range
        self.motion_modes, self.plan_modes = p.motion_modes, p.plan_modes
        self.ego_modes = NUM_COMMANDS * p.plan_modes
        self.box_enc = _mlp(6, d)
        self.agent_mode = nn.Embedding(p.motion_modes, d)
        self.ego_token = nn.Parameter(torch.zeros(d))
        self.ego_hist_enc = _mlp(3 * p.plan_history, d)
        self.ego_bev_enc = _mlp(2 * d, d)
        self.ego_mode = nn.Embedding(self.ego_modes, d)
        self.agent_set = AgentSetEncoder(d) if p.agent_set else None
        if p.enabled and p.temporal_lstm:
            self.agent_temporal = TemporalEncoder(d, p.motion_history)
            self.ego_temporal = TemporalEncoder(d, p.plan_history)
        elif p.enabled:
            self.agent_proj, self.ego_proj = nn.Linear(d, d), nn.Linear(d, d)
        if p.enabled:
            self.gnn = InteractionGNN(d, p.heads, p.gnn_layers, self.range)
            self.map_enc = nn.Linear(d, d)
        self.agent_heads = TrajectoryHeads(d, p.motion_steps, p.num_motion_states)
        self.ego_heads = TrajectoryHeads(d, p.plan_steps, p.num_motion_states)
        if p.cv_prior:  # residuals start small: the first plans lie around the constant-velocity prior
            with torch.no_grad():
                self.ego_heads.reg[-1].weight.mul_(0.1)
                self.ego_heads.reg[-1].bias.zero_()

    # ---- inputs Q_t^m ---------------------------------------------------------------------------
    def agent_inputs(self, feats: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
        """feats (B, Q, C), boxes (B, Q, 9) -> (B, Q, modes, C)."""
        b = boxes.detach()
        geo = torch.cat([b[..., :2] / self.range, b[..., 6:7].sin(), b[..., 6:7].cos(), b[..., 7:9] / 10.0], -1)
        x = feats + self.box_enc(geo)                                                 # (B, Q, C)
        return x[:, :, None, :] + self.agent_mode.weight[None, None]

    def ego_inputs(self, bev: torch.Tensor, ego_history: torch.Tensor, ego_mask: torch.Tensor,
                   agents: dict | None = None) -> torch.Tensor:
        """bev (B, C, H, W), ego_history (B, Tp, 2), mask (B, Tp), agents (boxes, scores; for
        `planner.agent_set`) -> (B, ego_modes, C)."""
        hb, wb = bev.shape[-2:]
        ch, cw = max(hb // 8, 1), max(wb // 8, 1)
        centre = bev[:, :, hb // 2 - ch: hb // 2 + ch, wb // 2 - cw: wb // 2 + cw].mean(dim=(2, 3))
        ctx = self.ego_bev_enc(torch.cat([centre, bev.mean(dim=(2, 3))], 1))          # (B, C)
        m = ego_mask.to(bev.dtype).unsqueeze(-1)
        hist = torch.cat([ego_history.to(bev.dtype) / 10.0 * m, m], -1).flatten(1)     # (B, 3 Tp)
        tok = self.ego_token + ctx + self.ego_hist_enc(hist)                          # (B, C)
        if self.agent_set is not None and agents is not None:
            tok = tok + self.agent_set(agents["boxes"], agents["scores"])
        return tok[:, None, :] + self.ego_mode.weight[None]

    # ---- Eq. 9 per slot ---------------------------------------------------------------------------
    def temporal(self, x_agents, x_ego, ids, slots: list[PlannerSlot]):
        """Eq. 9 for every slot: x_agents (B, Q, Sa, C), x_ego (B, Se, C), ids (B, Q) -> H of both."""
        if not self.p.temporal_lstm:
            return self.agent_proj(x_agents), self.ego_proj(x_ego)
        h_agents, h_ego = [], []
        for b, slot in enumerate(slots):
            idl = ids[b].tolist() if ids is not None else []
            seqs = [slot.agents.get(i) if i >= 0 else None for i in idl]
            h_a, new = self.agent_temporal(x_agents[b], seqs)
            slot.agents = {i: s for i, s in zip(idl, new) if i >= 0}   # ended tracks leave
            h_e, (slot.ego,) = self.ego_temporal(x_ego[b][None], [slot.ego])
            h_agents.append(h_a)
            h_ego.append(h_e[0])
        return torch.stack(h_agents), torch.stack(h_ego)

    # ---- forward --------------------------------------------------------------------------------
    def forward(self, bev, ego_history, ego_mask, slots: list[PlannerSlot], agents: dict | None,
                map_out: dict | None) -> dict:
        """agents: {feats (B, Q, C), boxes (B, Q, 9), valid (B, Q), ids (B, Q), scores (B, Q)} or None;
        map_out: MapHead dict."""
        bsz, d = bev.shape[0], bev.shape[1]
        ego_history, ego_mask = visible_ego_status(ego_history, ego_mask, self.p.ego_status)
        x_ego = self.ego_inputs(bev, ego_history, ego_mask, agents)                  # (B, Se, C)
        if agents is not None:
            x_ag = self.agent_inputs(agents["feats"], agents["boxes"])                # (B, Q, Sa, C)
            ids = agents["ids"]
        else:
            x_ag = bev.new_zeros(bsz, 0, self.motion_modes, d)
            ids = None
        if self.p.enabled:
            h_ag, h_ego = self.temporal(x_ag, x_ego, ids, slots)                      # Eq. 9
            z_ag, z_ego = self.interact(h_ag, h_ego, agents, map_out)                 # Eq. 10
        else:
            z_ag, z_ego = x_ag, x_ego
        ego = self.ego_heads(z_ego)                                                   # Eq. 11
        if self.p.cv_prior:
            prior = constant_velocity_prior(ego_history, ego_mask, self.p.plan_steps)  # (B, T, 2)
            ego["traj"] = ego["traj"] + prior[:, None].to(ego["traj"].dtype)
        out = self.decode_ego(ego)
        if agents is not None:
            a = self.agent_heads(z_ag)
            out.update(motion=a["traj"], motion_logits=a["logits"], motion_scores=a["logits"].softmax(-1),
                       motion_state_logits=a["state_logits"])
        return out

    def interact(self, h_ag, h_ego, agents, map_out):
        """Eq. 10 on the concatenated (agent, mode) and (ego, mode) nodes: Z = H + GNN(H), or Z = GNN(H)
        as printed when `planner.gnn_residual` is off. h_ag (B, Q, Sa, C), h_ego (B, Se, C) -> Z of both."""
        bsz, q, sa, d = h_ag.shape
        se = h_ego.shape[1]
        ego_xy = h_ego.new_zeros(bsz, 1, 2)
        if agents is not None:
            a_xy = agents["boxes"][..., :2].detach()
            a_feat = h_ag.mean(dim=2)                                                 # A: mode-pooled (B, Q, C)
            a_mask = agents["valid"].bool()
        else:
            a_xy, a_feat = ego_xy[:, :0], h_ag.new_zeros(bsz, 0, d)
            a_mask = torch.zeros(bsz, 0, dtype=torch.bool, device=h_ag.device)
        kv = torch.cat([a_feat, h_ego.mean(dim=1, keepdim=True)], 1)                 # agents + ego
        kv_xy = torch.cat([a_xy, ego_xy], 1)
        kv_mask = torch.cat([a_mask, torch.ones(bsz, 1, dtype=torch.bool, device=h_ag.device)], 1)
        nodes = torch.cat([h_ag.reshape(bsz, q * sa, d), h_ego], 1)
        nodes_xy = torch.cat([a_xy.repeat_interleave(sa, dim=1), ego_xy.expand(bsz, se, 2)], 1)
        if map_out is not None:
            map_feats = self.map_enc(map_out["map_feats"])
            map_xy = map_out["map_points"].detach().mean(dim=2)                       # (B, M, 2)
        else:
            map_feats = map_xy = None
        z = self.gnn(nodes, nodes_xy, kv, kv_xy, kv_mask, map_feats, map_xy)        # (B, Q Sa + Se, C)
        if self.p.gnn_residual:
            z = nodes + z
        return z[:, :q * sa].reshape(bsz, q, sa, d), z[:, q * sa:]

    def decode_ego(self, e: dict) -> dict:
        """Ego heads output over 3 x plan_modes modes -> per-command plans and the best mode of each."""
        b = e["logits"].shape[0]
        logits = e["logits"].view(b, NUM_COMMANDS, self.plan_modes)                   # (B, 3, Mp)
        traj = e["traj"].view(b, NUM_COMMANDS, self.plan_modes, *e["traj"].shape[-2:])
        best = logits.argmax(-1)                                                      # (B, 3)
        plan = traj.gather(2, best[..., None, None, None].expand(-1, -1, 1, *traj.shape[-2:])).squeeze(2)
        return {"plan": plan, "plan_all": traj, "plan_logits": logits, "plan_scores": logits.softmax(-1),
                "plan_state_logits": e["state_logits"].view(b, NUM_COMMANDS, self.plan_modes, -1)}
