"""RCTAD: the whole model (Fig. 2), one frame of B scene streams per call (docs/interfaces.md section 2).

forward(batch, state):
  1 reset the slots whose scene starts (`is_first`); ego motion since each slot's previous frame;
    tracker propagation (constant velocity + ego motion);
  2 BEV encoder (Eq. 1) on the six images (while training with loss.det_2d > 0, also the perspective
    auxiliary heatmaps of its image features, perspective_head.py);
  3 RCA (Algorithm 1, Eq. 2-8) per slot, its cues from the cheap heads (heatmap, Eq. 14 segmentation)
    run on the candidate BEV without gradient;
  4 Detection and Segmentation Head on the final BEV with the tracked instances as motion-guided track
    queries (Eq. 13), their embeddings gated by Eq. 6 from RCA's bank; vector map head;
  5 tracker update (ids), Eq. 6 observations; Temporal Trajectory Planner (Eq. 9-11);
  6 L_mem target: the previous reliable final BEV warped to this frame; state stored detached.
"""
from __future__ import annotations

import contextlib
import math

import torch
from torch import nn

from rctad.model.bev_encoder import BevEncoder
from rctad.model.det_head import DetSegHead
from rctad.model.map_head import MapHead
from rctad.model.params import ModelParams
from rctad.model.perception_loss import map_loss, perception_loss
from rctad.model.perspective_head import PerspectiveHead, perspective_term
from rctad.model.planner.planner import TemporalTrajectoryPlanner
from rctad.model.planning_loss import memory_loss, motion_loss, planning_loss, total_loss
from rctad.model.rca.module import RCA, CUE_KEYS, FrameContext
from rctad.model.rca.warp import delta_pose_between, warp_bev
from rctad.model.state import StreamState, init_state
from rctad.model.tracker import stack_motion_queries

KEYFRAME_DT = 0.5  # seconds between nuScenes key frames (2 Hz), used when the batch has no timestamps


@contextlib.contextmanager
def _frozen_norm(module: nn.Module):
    """Run `module` with its BatchNorm layers in eval mode (cue passes must not move running statistics)."""
    norms = [m for m in module.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm) and m.training]
    for m in norms:
        m.eval()
    try:
        yield
    finally:
        for m in norms:
            m.train()


def _full_precision(like: torch.Tensor):
    """Autocast off on `like`'s device (a no-op where it is off already, e.g. fp32 evaluation)."""
    if not torch.is_autocast_enabled(like.device.type):
        return contextlib.nullcontext()
    return torch.autocast(like.device.type, enabled=False)


class RCTAD(nn.Module):
    """Built by `rctad.model.build(cfg)` from its frozen ModelParams (params.py); keeps no Config."""

    def __init__(self, p: ModelParams):
        super().__init__()
        self.p = p
        self.grid = p.grid
        self.encoder = BevEncoder(p.encoder)
        self.rca = RCA(p.rca, p.grid, p.embed) if p.rca_enabled else None
        self.det_seg = DetSegHead(p.det) if p.det_seg_head else None
        self.map_head = MapHead(p.map)
        self.planner = TemporalTrajectoryPlanner(p.planner)
        use_2d = p.loss.weights.det_2d > 0 and p.det_seg_head
        self.perspective = PerspectiveHead(p.embed) if use_2d else None   # training-only auxiliary

    @property
    def _cue_fn(self):
        """RCA's cue callable, split into its affine first stage and the rest (RCA.cue_pre)."""
        fn = lambda bev: self.cue_heads(bev)  # noqa: E731
        fn.first, fn.rest = self._cue_first, self._cue_rest
        return fn

    def init_state(self, batch_size: int) -> StreamState:
        return init_state(self.p.rca, self.p.track, batch_size)

    def set_stage(self, stage: int) -> None:
        """The training stage about to run: stage 1 has RCA route every frame as reliable (RCA.warming_up)."""
        if self.rca is not None:
            self.rca.warmup = stage == 1

    # ---- RCA's cheap cue heads ----------------------------------------------------------------
    def cue_heads(self, bev: torch.Tensor) -> dict:
        """(1, C, H, W) -> heatmap and segmentation logits of the Detection and Segmentation Head (no grad)."""
        return self._cue_rest(self._cue_first(bev))

    def _cue_first(self, bev: torch.Tensor) -> dict:
        """The affine first layers (3x3 convolutions) of the heatmap and Eq. 14 heads. The cue heads run
        in fp32 under autocast too, as in calibration and evaluation (same cues, same R_t and routes)."""
        if self.det_seg is None:
            return {}
        with torch.no_grad(), _full_precision(bev):
            bev = bev.float()
            return {"heat": self.det_seg.heatmap[0](bev), "seg": self.det_seg.seg_head[0](bev)}

    def _cue_rest(self, pre: dict) -> dict:
        if self.det_seg is None:
            return {}
        with torch.no_grad(), _frozen_norm(self.det_seg), _full_precision(pre["heat"]):
            return {"heatmap": self.det_seg.heatmap[1:](pre["heat"].float().clone()),
                    "seg_logits": self.det_seg.seg_head[1:](pre["seg"].float().clone())}

    # ---- step 1 ---------------------------------------------------------------------------------
    def _begin(self, batch: dict, state: StreamState) -> list[torch.Tensor | None]:
        """Reset new scenes, propagate trackers; -> per slot delta pose prev -> cur (None without a previous frame)."""
        poses = batch["ego_to_global"]
        deltas = []
        for b, slot in enumerate(state.slots):
            if bool(batch["is_first"][b]):
                slot.reset()
            delta = None if slot.prev_pose is None else delta_pose_between(slot.prev_pose, poses[b])
            if delta is not None:
                slot.tracker.propagate(delta, self._dt(batch, b, slot))
            deltas.append(delta)
        return deltas

    @staticmethod
    def _dt(batch: dict, b: int, slot) -> float:
        ts = batch.get("timestamp")
        if ts is None or slot.prev_timestamp is None:
            return KEYFRAME_DT
        return max(float(ts[b] - slot.prev_timestamp) * 1e-6, 1e-3)

    # ---- step 3 ---------------------------------------------------------------------------------
    def _rca(self, bev: torch.Tensor, batch: dict, state: StreamState) -> tuple[torch.Tensor, list[dict]]:
        if self.rca is None:
            off = {k: math.nan for k in CUE_KEYS}
            return bev, [dict(off, R=math.nan, R_final=math.nan, route="off", iters=0) for _ in state.slots]
        finals, traces = [], []
        thr = self.p.track.new_threshold
        for b, slot in enumerate(state.slots):
            mem = slot.tracker
            has_prev = self.det_seg is not None and slot.frames > 0            # S_t needs a previous frame
            track_xy = mem.boxes[mem.scores >= thr, :2].to(bev.device) if has_prev else None
            ctx = FrameContext(images=batch["images"][b], pose=batch["ego_to_global"][b].double().cpu(),
                               cue_fn=self._cue_fn, track_xy=track_xy)
            final, trace = self.rca(bev[b], slot.rca, ctx)
            finals.append(final)
            traces.append(trace)
        return torch.stack(finals), traces

    # ---- step 4 ---------------------------------------------------------------------------------
    def _track_queries(self, state: StreamState, device):
        """Tracker motion queries, with each live instance's embedding replaced by its Eq. 6 bank embedding."""
        c = self.p.embed
        embeds, boxes, mask = stack_motion_queries([s.tracker for s in state.slots], self.p.track.max_instances,
                                                   c, device)
        if self.rca is None:
            return embeds, boxes, mask
        rows = []
        for b, slot in enumerate(state.slots):
            gated = slot.rca.bank.apply_pending(self.rca.gate)                      # Eq. 6, id -> h (C,)
            row = list(embeds[b].unbind(0))
            for k, i in enumerate(slot.tracker.ids.tolist()[: len(row)]):
                if i in gated:
                    row[k] = gated[i].to(device)
            rows.append(torch.stack(row))
        return torch.stack(rows), boxes, mask

    def _perceive(self, final: torch.Tensor, state: StreamState) -> dict:
        out = dict(self.map_head(final))
        if self.det_seg is not None:
            queries, boxes, mask = self._track_queries(state, final.device)
            out.update(self.det_seg(final, queries, mask, boxes))
        return out

    # ---- step 5 ---------------------------------------------------------------------------------
    def _track(self, out: dict, traces: list[dict], state: StreamState) -> tuple[torch.Tensor, torch.Tensor]:
        """Tracker update and Eq. 6 observations -> track_ids (B, Q) and the detection scores (B, Q)."""
        probs = out["det_logits"].detach().sigmoid()
        scores, labels = probs.max(-1)                                             # (B, Q)
        ids = []
        for b, slot in enumerate(state.slots):
            mem = slot.tracker
            slot_ids = mem.update(out["det_boxes"][b], scores[b], out["query_feats"][b], out["track_slot"][b],
                                  labels[b])
            ids.append(slot_ids.to(probs.device))
            if self.rca is not None:
                r_inst = scores[b] * float(traces[b]["R_final"])                   # R_t^i = R_t * score_i
                slot.rca.bank.observe(slot_ids.tolist(), out["query_feats"][b], r_inst)
                slot.rca.bank.forget(set(mem.ids.tolist()))
        return torch.stack(ids), scores

    # ---- step 6 ---------------------------------------------------------------------------------
    def _memory_target(self, final: torch.Tensor, deltas, state: StreamState):
        target = torch.zeros_like(final).detach()
        mask = final.new_zeros(final.shape[0], 1, *final.shape[-2:])
        for b, slot in enumerate(state.slots):
            if deltas[b] is None or slot.prev_final is None or not slot.prev_reliable:
                continue
            w, m = warp_bev(slot.prev_final[None], deltas[b][None].to(final.device), self.grid, return_mask=True)
            target[b], mask[b] = w[0], m[0]
        return target, mask

    def _end(self, batch: dict, out: dict, final: torch.Tensor, traces: list[dict], state: StreamState) -> None:
        tau = self.p.rca.tau
        ts = batch.get("timestamp")
        for b, slot in enumerate(state.slots):
            pose = batch["ego_to_global"][b].double().cpu()
            slot.prev_final, slot.prev_pose = final[b].detach(), pose
            slot.prev_reliable = self.rca is None or traces[b]["R_final"] >= tau
            slot.prev_timestamp = None if ts is None else float(ts[b])
            slot.frames += 1
            if self.rca is not None and "seg_logits" in out:
                slot.rca.prev_occ = torch.sigmoid(out["seg_logits"][b].detach().float())
                slot.rca.prev_pose = pose
        state.detach_()

    # ---- forward --------------------------------------------------------------------------------
    encoder_cache = None   # an rctad.runtime.encoder_cache.EncoderCache: evaluations, frozen-encoder stages

    def _encode(self, batch: dict):
        """Eq. 1: BEV (B, C, Hb, Wb) and FPN features, from the cache when one is set and the encoder is
        fixed: in eval mode, and either under no_grad or with every encoder parameter frozen (a stage
        that does not train it, `train.stage2_perception_lr_mult=0`)."""
        args = (batch["images"], batch["intrinsics"], batch["cam_to_ego"])
        if self.encoder_cache is None or self.encoder.training:
            return self.encoder.encode(*args)
        if torch.is_grad_enabled() and any(p.requires_grad for p in self.encoder.parameters()):
            return self.encoder.encode(*args)
        with torch.no_grad():
            return self.encoder_cache.encode(self.encoder, *args)

    def forward(self, batch: dict, state: StreamState) -> tuple[dict, StreamState]:
        if len(state) != batch["images"].shape[0]:
            raise ValueError(f"state has {len(state)} slots but the batch {batch['images'].shape[0]}")
        deltas = self._begin(batch, state)
        bev, feats = self._encode(batch)                                                 # (B, C, Hb, Wb)
        final, traces = self._rca(bev, batch, state)                                     # (B, C, Hb, Wb)
        out = self._perceive(final, state)
        if self.perspective is not None and self.perspective.training:   # not in eval, nor where a stage freezes it
            out["heatmap_2d"] = self.perspective(feats[0])                               # (B, N, 10, h, w)
        agents = None
        if self.det_seg is not None:
            out["track_ids"], scores = self._track(out, traces, state)
            agents = {"feats": out["query_feats"], "boxes": out["det_boxes"], "valid": out["query_valid"],
                      "ids": out["track_ids"], "scores": scores}
        plan = self.planner(final, batch["ego_history"], batch["ego_history_mask"],
                            [s.planner for s in state.slots], agents, out)
        out.update(plan)
        cmd = batch["command"].to(final.device).long()
        out["plan_selected"] = out["plan"][torch.arange(cmd.shape[0], device=cmd.device), cmd]  # (B, T, 2)
        out["mem_target"], out["mem_mask"] = self._memory_target(final, deltas, state)
        out["bev"], out["bev_raw"], out["reliability"] = final, bev, traces
        self._end(batch, out, final, traces, state)
        return out, state

    # ---- losses ---------------------------------------------------------------------------------
    def loss(self, out: dict, batch: dict, stage: int = 2) -> dict:
        """Eq. 15 over the valid slots; stage 1 leaves the planner terms out."""
        lp, dev = self.p.loss, out["bev"].device
        batch = dict(batch, valid=batch.get("valid", torch.ones(out["bev"].shape[0], dtype=torch.bool)).to(dev))
        if self.det_seg is not None:
            perception = perception_loss(out, batch["targets"], batch["seg"], lp, valid=batch["valid"])
        else:
            parts = map_loss(out, batch["targets"], batch["valid"], lp)
            perception = {**parts, "map": lp.weights.map * (parts["map_cls"] + parts["map_pts"])}
        if "heatmap_2d" in out:
            perception["det_2d"] = perspective_term(out, batch, lp, batch["valid"])
        trajectory = {"mem": memory_loss(out, batch)}
        if stage != 1:
            plan = planning_loss(out, batch, lp)
            trajectory["plan"] = plan["total"]
            perception.update({f"plan_{k}": v.detach() for k, v in plan.items() if k != "total"})
            if "motion" in out:
                motion = motion_loss(out, batch, lp)
                trajectory["motion"] = motion["total"]
                perception.update({f"motion_{k}": v.detach() for k, v in motion.items() if k != "total"})
        weighted = total_loss(perception, trajectory, lp)
        return {**{k: v for k, v in perception.items() if k not in weighted}, **weighted}
