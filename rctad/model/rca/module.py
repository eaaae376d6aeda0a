"""RCA: Reliable Context Awareness, Algorithm 1 run step by step on one stream slot.

Per frame and slot (f_t (C, H, W) from the BEV encoder):
  step 0  memory ages by one frame;
  step 1  `score`: the five cues of f_t (cues.py, via the cheap cue heads) and R_t (Eq. 2);
  step 2  `route`: first frame of a scene (empty bank) -> "first"; R_t >= tau -> "reliable": f_t goes
          to the bank unchanged, M_t = M_{t-1};
  step 3  `meta_update`: for k = 1..K_r blend with the warped argmax-R bank frame (Eq. 3-4), re-score
          (Eq. 2) and stop at R >= tau ("repaired"); otherwise take the warped best history
          ("fallback"). f~_t is pushed into the FILO buffer (Eq. 5) and stored in the bank;
  step 4  `maintain`: FILO eviction, promotion and decay (every frame; with `rca.maintain_reliable_frames`
          off only on the meta-update path, as Algorithm 1 skips it for reliable frames);
  step 5  `aggregate`: Eq. 7 over f~_t and the warped memory, then Eq. 8 channel attention against
          f~_t (`rca.attention_input = "accepted"`) or the paper's f_t ("raw").
The other departures, each a switch: `rca.conf_cue` (cues.py), `rca.calibrate_cues` (the two-point cue
calibration on or off), `rca.fallback_reliability` (`bank_entry`); docs/paper-to-code.md lists them.
Decisions (routing, loop exit) are not differentiable; the blend of Eq. 4, Eq. 7 and Eq. 8 are.
The historical fallback carries no gradient to f_t (its value is detached history); while training with
`rca.straight_through` (default) the identity gradient is passed to f_t instead, so that the encoder
still learns on frames RCA does not trust (an untrained model trusts none).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import torch
from torch import nn

from rctad.geometry import BevGrid
from rctad.model.params import RCAParams
from rctad.model.rca import cues as C
from rctad.model.rca.bank import MemoryBank, ReliabilityGate
from rctad.model.rca.filo import FiloBuffer, decay_weight
from rctad.model.rca.fusion import ChannelAttention, reliability_fusion
from rctad.model.rca.score import blend_weight, reliability_score
from rctad.model.rca.warp import cell_centers, delta_pose_between, warp_bev

# (1, C, H, W) BEV -> {"seg_logits", "heatmap", "det_logits"} (each or None). Optionally split into an
# affine `first(bev)` and the rest `rest(first_out)` (see RCA.cue_pre), which makes re-scoring cheap.
CueFn = Callable[[torch.Tensor], dict]
CUE_KEYS = ("iou", "conf", "entropy", "stability", "clarity")


@dataclass
class RcaSlot:
    """RCA's state for one stream slot: short-term buffer, long-term bank, previous occupancy."""

    buffer: FiloBuffer
    bank: MemoryBank
    prev_occ: torch.Tensor | None = None      # (K, H, W) occupancy of the previous frame's output
    prev_pose: torch.Tensor | None = None     # (4, 4) float64 ego-to-global of that frame

    @staticmethod
    def create(p: RCAParams) -> "RcaSlot":
        return RcaSlot(FiloBuffer(p.capacity, p.decay_beta), MemoryBank(p.bank_size))

    def reset(self) -> None:
        self.buffer.reset()
        self.bank.reset()
        self.prev_occ = self.prev_pose = None

    def detach_(self) -> None:
        self.buffer.detach_()
        self.bank.detach_()
        if self.prev_occ is not None:
            self.prev_occ = self.prev_occ.detach()


@dataclass
class FrameContext:
    """What RCA needs of the current frame besides f_t (one slot)."""

    images: torch.Tensor                      # (cams, 3, H, W) normalised
    pose: torch.Tensor                        # (4, 4) float64 ego-to-global
    cue_fn: CueFn
    track_xy: torch.Tensor | None = None      # (N, 2) tracks propagated to this frame (ego metres)
    clarity: float | None = None              # P_t, computed once per frame
    prev_occ_warped: tuple | None = None      # previous occupancy warped here, and its mask (cache)
    pre_t: object = None                      # cue_pre(f_t) (cache)
    trace: dict = field(default_factory=dict)


class RCA(nn.Module):
    """Reliable Context Awareness (Section III-B, Algorithm 1). Parameters: CA (Eq. 8), gate g (Eq. 6)."""

    def __init__(self, p: RCAParams, grid: BevGrid, embed: int):
        super().__init__()
        self.p = p
        self.grid = grid
        self.warmup = False        # stage-1 training sets it (RCTAD.set_stage); see `warming_up`
        self.channel_attention = ChannelAttention(embed)
        self.gate = ReliabilityGate()
        res = max(self.grid.resolution)
        self.match_radius = max(2.0, 1.5 * res)
        self.register_buffer("cell_xy", cell_centers(self.grid), persistent=False)
        # Clean-frame reference and no-signal floor of each cue (CUE_KEYS order), set by
        # `rctad.train.calibrate` after each training stage; NaN: not calibrated, cues enter Eq. 2 as computed.
        self.register_buffer("cue_reference", torch.full((len(CUE_KEYS),), float("nan")))
        self.register_buffer("cue_floor", torch.full((len(CUE_KEYS),), float("nan")))

    # ---- step 1 ---------------------------------------------------------------------------------
    @staticmethod
    def cue_pre(f: torch.Tensor, ctx: FrameContext):
        """The affine first stage of the cue heads on f (C, H, W) (f itself when the heads are not split).

        Because lambda + (1 - lambda) = 1, an affine layer commutes with the Eq. 4 blend:
        first(lambda a + (1 - lambda) b) = lambda first(a) + (1 - lambda) first(b). The meta-update
        therefore blends these cached outputs and runs only the cheap rest of the heads per iteration.
        """
        first = getattr(ctx.cue_fn, "first", None)
        with torch.no_grad():
            return first(f.detach()[None]) if first is not None else f.detach()[None]

    @staticmethod
    def blend_pre(lam: float, a, b):
        if isinstance(a, dict):
            return {k: lam * a[k] + (1.0 - lam) * b[k] for k in a}
        return lam * a + (1.0 - lam) * b

    def cues(self, f: torch.Tensor | None, slot: RcaSlot, ctx: FrameContext, pre=None) -> dict:
        """The five Eq. 2 cues of a candidate feature f (C, H, W), or of its cached `cue_pre` (None where
        unavailable)."""
        with torch.no_grad():
            rest = getattr(ctx.cue_fn, "rest", None)
            if pre is None:
                pre = self.cue_pre(f, ctx)
            heads = rest(pre) if rest is not None else ctx.cue_fn(pre)
            seg = heads.get("seg_logits")
            heat = heads.get("heatmap")
            det = heads.get("det_logits")
            seg = None if seg is None else seg[0]
            heat = None if heat is None else heat[0]
            iou = None
            if seg is not None and slot.prev_occ is not None:
                if ctx.prev_occ_warped is None:                              # once per frame
                    ctx.prev_occ_warped = self.warp_to(slot.prev_occ, slot.prev_pose, ctx.pose, with_mask=True)
                iou = C.iou_cue(C.occupancy(seg), *ctx.prev_occ_warped)
            stability = None
            if heat is not None and ctx.track_xy is not None:
                det_xy = C.peak_positions(heat, self.p.num_queries, self.p.track_new_threshold, self.cell_xy)
                stability = C.stability_cue(ctx.track_xy.to(det_xy.device), det_xy, self.match_radius)
            if ctx.clarity is None:
                ctx.clarity = C.clarity_cue(ctx.images)
            raw = {"iou": iou,
                   "conf": C.conf_cue(heat, None if det is None else det[0], self.p.topk_conf, self.p.conf_cue),
                   "entropy": C.entropy_cue(seg), "stability": stability, "clarity": ctx.clarity}
            if not self.p.calibrate_cues:                                   # the paper's form: cues as computed
                return raw
            return C.calibrate_cues(raw, self.cue_reference.tolist(), CUE_KEYS, self.cue_floor.tolist())

    def use_alphas(self, alphas: tuple[float, ...]) -> None:
        """Score Eq. 2 with these weights from now on (the fit of rctad/train/calibrate.py)."""
        from dataclasses import replace
        self.p = replace(self.p, alphas=tuple(float(a) for a in alphas))

    def score(self, cues: dict) -> float:
        """Eq. 2 on a cue dict."""
        return float(reliability_score(*(cues[k] for k in CUE_KEYS), alphas=self.p.alphas))

    # ---- helpers --------------------------------------------------------------------------------
    def warp_to(self, feature: torch.Tensor, pose_from: torch.Tensor, pose_to: torch.Tensor,
                with_mask: bool = False):
        """Warp(f, delta pose): (C, H, W) stored at pose_from -> current frame at pose_to."""
        delta = delta_pose_between(pose_from, pose_to).to(feature.device)[None]
        out = warp_bev(feature[None], delta, self.grid, return_mask=with_mask)
        return (out[0][0], out[1][0]) if with_mask else out[0]

    # ---- step 3 ---------------------------------------------------------------------------------
    def meta_update(self, f_t: torch.Tensor, r_t: float, slot: RcaSlot, ctx: FrameContext):
        """Bounded meta-update (Eq. 3-4): returns (f~_t, R~_t, route, iterations)."""
        f_k, r_k, warped, best = f_t, r_t, None, None
        pre_k = ctx.pre_t if ctx.pre_t is not None else self.cue_pre(f_t, ctx)
        for k in range(1, self.p.max_iters + 1):
            m_star = slot.bank.best()                                         # Eq. 3
            if m_star is not best:
                best, warped = m_star, self.warp_to(m_star.feature, m_star.pose, ctx.pose)
                pre_w = self.cue_pre(warped, ctx)
            lam = blend_weight(r_k, best.reliability)                         # Eq. 4, lambda^(k)
            f_k = lam * f_k + (1.0 - lam) * warped                            # Eq. 4, f_t^(k)
            pre_k = self.blend_pre(lam, pre_k, pre_w)                         # the same blend, cue-head side
            r_k = self.score(self.cues(None, slot, ctx, pre=pre_k))           # re-score by Eq. 2
            ctx.trace.setdefault("R_iters", []).append(r_k)
            if r_k >= self.p.tau:
                return f_k, r_k, "repaired", k
        best = slot.bank.best()
        fallback = self.warp_to(best.feature, best.pose, ctx.pose)            # historical fallback
        return fallback, best.reliability, "fallback", self.p.max_iters

    # ---- step 5 ---------------------------------------------------------------------------------
    def aggregate(self, f_acc: torch.Tensor, r_acc: float, slot: RcaSlot, ctx: FrameContext,
                  exclude: list = (), f_ref: torch.Tensor | None = None) -> torch.Tensor:
        """Eq. 7 over f~_t and the warped memory members, then Eq. 8 CA(F_fused, f_ref) with f_ref the
        accepted f~_t (default) or, passed in, the encoder's f_t (`rca.attention_input = "raw"`, the
        paper's form): returns F_final (C, H, W)."""
        feats, poses, rel = [], [], []
        if self.p.filo:
            for e in slot.buffer.entries:
                if not any(e is x for x in exclude):
                    feats.append(e.feature), poses.append(e.pose), rel.append(e.reliability * e.weight)
        for m in slot.bank.frames:
            if not any(m is x for x in exclude):
                feats.append(m.feature), poses.append(m.pose)
                rel.append(m.reliability * decay_weight(m.age, self.p.decay_beta))
        members, weights = [f_acc[None]], [r_acc]
        if feats:
            delta = torch.stack([delta_pose_between(p, ctx.pose) for p in poses]).to(f_acc.device)
            members.append(warp_bev(torch.stack(feats), delta, self.grid))  # (N, C, H, W)
            weights += rel
        fused = reliability_fusion(torch.cat(members), torch.tensor(weights, device=f_acc.device))
        ref = f_acc if f_ref is None else f_ref
        return self.channel_attention(fused[None], ref[None])[0]             # Eq. 8

    @property
    def warming_up(self) -> bool:
        """Stage-1 training routes every frame as reliable (`rca.route_in_stage1` off): the cues come
        from the model's own heads, which are untrained then, so R_t says nothing yet and a repair or
        fallback would train the heads on history instead of the frame their targets belong to. The
        cues are still computed and traced, the bank is filled and Eq. 7-8 train. Stage 2 and
        evaluation run Algorithm 1 in full."""
        return self.training and self.warmup and not self.p.route_in_stage1

    def bank_entry(self, route: str, r_acc: float, r_t: float) -> float | None:
        """The R the accepted frame enters the bank with (None: not stored). A fallback frame is warped
        history; stored with that history's R_m* ("source") it can stay argmax R over a burst longer
        than the bank and be re-warped again and again. "frame" stores it with the frame's own R_t
        (< tau), "skip" leaves it out of the bank. The paper stores f~_t and does not say with which R."""
        if route != "fallback" or self.p.fallback_reliability == "source":
            return r_acc
        return r_t if self.p.fallback_reliability == "frame" else None

    # ---- Algorithm 1 ----------------------------------------------------------------------------
    def forward(self, f_t: torch.Tensor, slot: RcaSlot, ctx: FrameContext) -> tuple[torch.Tensor, dict]:
        """Algorithm 1 on one slot: f_t (C, H, W) -> (F_final (C, H, W), trace)."""
        slot.buffer.tick()                                                    # step 0: ageing
        slot.bank.tick()
        ctx.pre_t = self.cue_pre(f_t, ctx)
        cues = self.cues(f_t, slot, ctx, pre=ctx.pre_t)                       # step 1
        r_t = self.score(cues)
        trace = dict(cues, R=r_t, iters=0)
        ctx.trace = trace
        exclude: list = []                                                    # this frame's own entries
        if len(slot.bank) == 0:                                               # step 2: nothing to repair with
            f_acc, r_acc, route = f_t, r_t, "first"
        elif r_t >= self.p.tau:                                         # step 2: reliable, M_t = M_{t-1}
            f_acc, r_acc, route = f_t, r_t, "reliable"
        elif self.warming_up:                                                 # stage-1 training: no repair yet
            f_acc, r_acc, route = f_t, r_t, "warmup"
        else:                                                                 # step 3
            f_acc, r_acc, route, trace["iters"] = self.meta_update(f_t, r_t, slot, ctx)
            if route == "fallback" and self.training and self.p.straight_through:
                f_acc = f_acc + (f_t - f_t.detach())                          # value: history; grad: to f_t
            if self.p.filo:
                exclude.append(slot.buffer.push(f_acc, r_acc, ctx.pose))      # Eq. 5
        stored = self.bank_entry(route, r_acc, r_t)
        if stored is not None:                                                # reliable: f_t unchanged
            exclude.append(slot.bank.store(f_acc, stored, ctx.pose))
        if self.p.filo and (self.p.maintain_reliable_frames or route in ("repaired", "fallback")):
            slot.buffer.maintain()                                            # step 4
        f_ref = f_t if self.p.attention_input == "raw" else None
        final = self.aggregate(f_acc, r_acc, slot, ctx, exclude, f_ref)       # step 5
        trace.update(route=route, R_final=r_acc)
        return final, trace
