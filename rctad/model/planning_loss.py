"""Trajectory losses (Eq. 12 for the ego plan, its winner-take-all form for agent motion), the memory
consistency loss L_mem and the total of Eq. 15.

Motion-state labels (Psi_stat targets, `motion_state_labels`), from a GT future of T steps at dt = 0.5 s
starting at the agent (offsets; the first displacement is from the current position):
  speeds v_k = |p_k - p_{k-1}| / dt over the valid steps;
  0 "stopped"        mean speed < STOP_SPEED (1.0 m/s);
  2 "changing speed" otherwise, when |v_last - v_first| / ((n - 1) dt) >= ACCEL (1.0 m/s^2): accelerating
                     or braking;
  1 "cruising"       otherwise.
Fewer than 2 valid steps: label -1 (ignored).

Every mean over a count of the local batch (sequences, valid future coordinates, labelled states, masked
cells) divides by `loss_norm.global_count` of it, so that DDP gives the gradients of one process on the
global batch; the collectives run on every rank also when its count is zero.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from rctad.model.loss_norm import global_count
from rctad.model.det_targets import trainable_boxes
from rctad.model.matcher import match_detections
from rctad.model.params import LossParams

DT = 0.5
STOP_SPEED = 1.0
ACCEL = 1.0


def motion_state_labels(traj: torch.Tensor, mask: torch.Tensor, dt: float = DT) -> torch.Tensor:
    """traj (N, T, 2) offsets from the current position, mask (N, T) bool -> (N,) long in {-1, 0, 1, 2}."""
    prev = torch.cat([torch.zeros_like(traj[:, :1]), traj[:, :-1]], 1)
    speed = (traj - prev).norm(dim=-1) / dt                                         # (N, T)
    valid = mask.bool() & torch.cat([torch.ones_like(mask[:, :1]), mask[:, :-1]], 1).bool()
    labels = torch.full((traj.shape[0],), -1, dtype=torch.long, device=traj.device)
    for n in range(traj.shape[0]):
        v = speed[n][valid[n]]
        if v.numel() < 2:
            continue
        if float(v.mean()) < STOP_SPEED:
            labels[n] = 0
        elif abs(float(v[-1] - v[0])) / ((v.numel() - 1) * dt) >= ACCEL:
            labels[n] = 2
        else:
            labels[n] = 1
    return labels


def winner_mode(traj: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """traj (N, S, T, 2), gt (N, T, 2), mask (N, T) -> (N,) mode with the least masked mean L2 (ADE)."""
    err = (traj - gt[:, None]).norm(dim=-1)                                         # (N, S, T)
    m = mask[:, None].to(err.dtype)
    return ((err * m).sum(-1) / m.sum(-1).clamp_min(1.0)).argmin(-1)


def trajectory_loss(logits, traj, state_logits, gt, mask, lam_cls: float, lam_reg: float, lam_stat: float,
                    num_states: int) -> dict:
    """Eq. 12 (winner-take-all): lambda_cls CE(p, winner) + lambda_reg ||y_winner - y||_1 + lambda_stat CE(s, s*).

    logits (N, S), traj (N, S, T, 2), state_logits (N, S, states), gt (N, T, 2), mask (N, T) bool.
    Returns cls, reg, stat (each averaged over the sequences, valid coordinates, labelled sequences of
    the global batch) and their weighted sum `total`. N may be 0 (the normalisers are still reduced).
    """
    zero = traj.sum() * 0.0
    traj, gt = traj.float(), gt.float()              # fp32 under autocast: GT never in the prediction dtype
    logits, state_logits = logits.float(), state_logits.float()
    m = mask.float()[..., None]                                                     # (N, T, 1)
    with torch.no_grad():
        states = motion_state_labels(gt, mask).clamp_max(num_states - 1)            # (N,)
    keep = states >= 0
    n_seq = global_count(traj.shape[0], traj.device)
    n_coord = global_count(m.sum() * 2, traj.device)
    n_stat = global_count(keep.sum(), traj.device)
    if traj.shape[0] == 0:
        return {"cls": zero, "reg": zero, "stat": zero, "total": zero}
    with torch.no_grad():
        win = winner_mode(traj.detach(), gt, mask)                                  # (N,)
    ar = torch.arange(traj.shape[0], device=traj.device)
    cls = F.cross_entropy(logits, win, reduction="sum") / n_seq
    reg = ((traj[ar, win] - gt).abs() * m).sum() / n_coord
    stat = zero
    if keep.any():
        stat = F.cross_entropy(state_logits[ar, win][keep], states[keep], reduction="sum") / n_stat
    return {"cls": cls + zero, "reg": reg + zero, "stat": stat + zero,
            "total": lam_cls * cls + lam_reg * reg + lam_stat * stat + zero}


def planning_loss(out: dict, batch: dict, p: LossParams) -> dict:
    """Eq. 12 for the ego: over the modes of the batch's command; slots with a valid future only."""
    valid = batch["valid"].to(out["plan_all"].device).bool()
    mask = batch["ego_future_mask"].to(valid.device).bool()
    keep = valid & mask.any(1)
    cmd = batch["command"].to(valid.device).long()
    ar = torch.arange(cmd.shape[0], device=valid.device)
    lw = p.weights
    return trajectory_loss(out["plan_logits"][ar, cmd][keep], out["plan_all"][ar, cmd][keep],
                           out["plan_state_logits"][ar, cmd][keep], batch["ego_future"].to(valid.device)[keep].float(),
                           mask[keep], lw.plan_cls, lw.plan_reg, lw.plan_stat, p.num_motion_states)


def motion_loss(out: dict, batch: dict, p: LossParams) -> dict:
    """Winner-take-all agent motion (Eq. 12 form) on the queries the detection matcher assigns to GT boxes
    (same Hungarian protocol as L_det, last decoder layer); GT offsets = agent_future - box centre."""
    cell = torch.tensor(list(p.cell_size), device=out["motion"].device)
    logits, traj, states, gts, masks = [], [], [], [], []
    for b, t in enumerate(batch["targets"]):
        det_gt = trainable_boxes(t, p.grid.range)                  # the boxes L_det learns from
        if not bool(batch["valid"][b]) or det_gt["labels"].numel() == 0:
            continue
        gt_boxes = det_gt["boxes"].to(out["det_boxes"].device).float()          # GT stays fp32 under autocast
        with torch.no_grad():
            q, g = match_detections(out["det_logits"][b], out["det_boxes"][b], out["query_valid"][b], gt_boxes,
                                    det_gt["labels"].to(gt_boxes.device).long(), cell)
        q, g = q.to(gt_boxes.device), g.to(gt_boxes.device)
        g_all = det_gt["index"].to(gt_boxes.device)[g]                   # row in the sample's full box list
        fut_mask = t["agent_future_mask"].to(gt_boxes.device).bool()[g_all]
        has = fut_mask.any(1)
        q, g, g_all, fut_mask = q[has], g[has], g_all[has], fut_mask[has]
        logits.append(out["motion_logits"][b, q])
        traj.append(out["motion"][b, q])
        states.append(out["motion_state_logits"][b, q])
        gts.append(t["agent_future"].to(gt_boxes.device).float()[g_all] - gt_boxes[g, None, :2])
        masks.append(fut_mask)
    if not traj:  # no GT agent here: empty (0, ...) inputs, so that the normalisers are still reduced
        horizon = out["motion"].shape[-2]
        logits, traj = [out["motion_logits"][0, :0]], [out["motion"][0, :0]]
        states = [out["motion_state_logits"][0, :0]]
        gts = [out["motion"].new_zeros(0, horizon, 2, dtype=torch.float32)]
        masks = [torch.zeros(0, horizon, dtype=torch.bool, device=out["motion"].device)]
    lw = p.weights
    return trajectory_loss(torch.cat(logits), torch.cat(traj), torch.cat(states), torch.cat(gts), torch.cat(masks),
                           lw.plan_cls, lw.plan_reg, lw.plan_stat, p.num_motion_states)


def memory_loss(out: dict, batch: dict) -> torch.Tensor:
    """L_mem: temporal consistency, mean (1 - cosine) over cells between the final BEV of this frame and the
    previous frame's final BEV (detached) warped to this pose, where the previous frame was reliable and the
    warp covers the cell (`out["mem_mask"]` (B, 1, H, W), zero elsewhere); normalised by the global number
    of such cells."""
    bev, target, m = out["bev"].float(), out["mem_target"].float(), out["mem_mask"].float()   # fp32 under autocast
    valid = batch["valid"].to(bev.device).to(bev.dtype).view(-1, 1, 1, 1)
    m = m * valid
    cos = F.cosine_similarity(bev, target.detach(), dim=1, eps=1e-6).unsqueeze(1)  # (B, 1, H, W)
    return ((1.0 - cos) * m).sum() / global_count(m.sum())


EQ15_TERMS = ("det", "det_heatmap", "det_2d", "seg", "map", "plan", "motion", "mem")


def total_loss(perception: dict, trajectory: dict, p: LossParams) -> dict:
    """Eq. 15: lambda_det L_det + lambda_seg L_seg + lambda_plan L_plan + lambda_map L_map + lambda_mem L_mem.

    perception: the weighted det (+ det_heatmap and det_2d, its dense BEV and image auxiliaries), seg, map of `perception_loss`;
    trajectory: the unweighted plan (ego, Eq. 12), motion (agents, WTA) and mem. The trajectory term of
    Eq. 15 is lambda_plan L_plan + lambda_motion L_motion. Absent terms (switched off, stage 1) are left out.
    Returns every weighted term and `total`.
    """
    lw = p.weights
    weights = {"plan": lw.plan, "motion": lw.motion, "mem": lw.mem}
    out = {k: perception[k] for k in ("det", "det_heatmap", "det_2d", "seg", "map") if k in perception}
    out.update({k: weights[k] * v for k, v in trajectory.items() if k in weights})
    out["total"] = sum(out[k] for k in EQ15_TERMS if k in out)
    return out
