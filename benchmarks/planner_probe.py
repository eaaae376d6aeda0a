"""Can the planner learn on this perception? Eq. 9-12 trained alone on frozen perception, ego ADE per command.

    python benchmarks/planner_probe.py --checkpoint runs/curve/stage1.pt --epochs 10 \
        [--fresh] [--lr 1e-3] [--set planner.gnn_residual=false ...]

The checkpoint's perception (backbone, BEV encoder, RCA, heads) runs once over the training and the val
split in eval mode, and the planner's inputs of every frame are kept in memory: final BEV, past ego
positions, agent queries (features, boxes, validity, track ids) and map elements. A planner (the
checkpoint's weights, or new ones with --fresh) is then trained alone on the training frames in scene
order: its Eq. 9 state is carried between frames and reset at scene starts, one frame per AdamW step, the
stage-2 ego loss (Eq. 12 over the modes of the frame's command). After every epoch it is scored on val:
mean ADE over the 6 future steps of the chosen mode, of the best mode (an oracle) and of constant
velocity, over all frames with a full future and per command.

Stage 2 trains perception and planner together at about 1 step/s on 2 cores; this isolates the planner,
so that a planner that cannot learn is told apart from one that has not had the steps.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from rctad.config import COMMANDS, parse_sets
from rctad.runtime.model_io import load_model_for_eval
from rctad.model.planner.planner import PlannerSlot, TemporalTrajectoryPlanner, constant_velocity_prior
from rctad.model.planning_loss import planning_loss
from rctad.pipeline import build_eval_stream, ensure_dataroot, split_records
from rctad.model.params import loss_params, planner_params


def planner_inputs(model, cfg, dataroot, split: str, corruption=None) -> list[dict]:
    """Every frame of `split` in scene order (under `corruption`, a Schedule, if given) -> the arguments
    of the planner's forward and the ego GT."""
    seen: dict = {}
    forward = model.planner.forward

    def keep(bev, ego_history, ego_mask, slots, agents, map_out):
        seen.update(bev=bev, ego_history=ego_history, ego_mask=ego_mask, agents=agents,
                    map_out={k: map_out[k] for k in ("map_feats", "map_points")})
        return forward(bev, ego_history, ego_mask, slots, agents, map_out)

    model.planner.forward = keep
    frames, state = [], model.init_state(1)
    with torch.no_grad():
        for batch in build_eval_stream(cfg, dataroot, split_records(cfg, dataroot, split), corruption=corruption):
            _, state = model(batch, state)
            frames.append(dict(seen, is_first=bool(batch["is_first"][0]), valid=bool(batch["valid"][0]),
                               command=int(batch["command"][0]), future=batch["ego_future"][0].float(),
                               token=batch["sample_token"][0], scene=batch["scene_name"][0],
                               future_mask=batch["ego_future_mask"][0].bool()))
    model.planner.forward = forward
    return frames


def play(planner, frames: list[dict], cfg, opt=None) -> tuple[list[tuple], float]:
    """One pass in scene order (training when `opt` is given) -> rows (chosen, oracle, CV ADE, command), mean L1."""
    planner.train(opt is not None)
    slot, rows, l1 = PlannerSlot(), [], []
    for f in frames:
        if f["is_first"]:
            slot.reset()
        with torch.set_grad_enabled(opt is not None):
            out = planner(f["bev"], f["ego_history"], f["ego_mask"], [slot], f["agents"], f["map_out"])
        if opt is not None and f["valid"] and f["future_mask"].any():
            batch = {"valid": torch.tensor([True]), "command": torch.tensor([f["command"]]),
                     "ego_future": f["future"][None], "ego_future_mask": f["future_mask"][None]}
            loss = planning_loss(out, batch, loss_params(cfg))
            opt.zero_grad()
            loss["total"].backward()
            torch.nn.utils.clip_grad_norm_(planner.parameters(), cfg.train.grad_clip)
            opt.step()
            l1.append(float(loss["reg"].detach()))
        if f["valid"] and f["future_mask"].all():
            rows.append(ade_row(out, f))
    return rows, (sum(l1) / len(l1) if l1 else float("nan"))


def ade_row(out: dict, f: dict) -> tuple[float, float, float, int]:
    cmd, gt = f["command"], f["future"]
    ade = (out["plan_all"][0, cmd].detach() - gt).norm(dim=-1).mean(-1)                 # (modes,)
    chosen = int(out["plan_logits"][0, cmd].argmax())
    cv = constant_velocity_prior(f["ego_history"], f["ego_mask"], gt.shape[0])[0]
    return float(ade[chosen]), float(ade.min()), float((cv - gt).norm(dim=-1).mean()), cmd


def summary(rows: list[tuple]) -> str:
    """'ADE chosen / oracle / CV' over all frames and per command."""
    def cell(sel):
        t = torch.tensor([r[:3] for r in sel])
        return f"{len(sel)} frames {t[:, 0].mean():.2f} / {t[:, 1].mean():.2f} / {t[:, 2].mean():.2f}"
    parts = [f"all {cell(rows)}"]
    parts += [f"{name} {cell(sel)}" for k, name in enumerate(COMMANDS) if (sel := [r for r in rows if r[3] == k])]
    return " | ".join(parts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True, help="an rctad checkpoint (stage1.pt, final.pt)")
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--fresh", action="store_true", help="new planner weights instead of the checkpoint's")
    ap.add_argument("--set", action="append", default=[], dest="sets", help="planner or loss key=value")
    args = ap.parse_args()
    sets = parse_sets(args.sets)   # the perception features are extracted once, before the overrides apply
    for key in sets:
        if not key.startswith(("planner.", "loss.")):
            ap.error(f"--set {key}=...: only planner.* and loss.* keys change the probe")
    model, cfg = load_model_for_eval(Path(args.checkpoint), {}, torch.device("cpu"))
    cfg, dataroot = ensure_dataroot(cfg)
    train_frames = planner_inputs(model, cfg, dataroot, cfg.data.train_split)
    val_frames = planner_inputs(model, cfg, dataroot, cfg.data.val_split)
    cfg = cfg.with_overrides(sets)
    torch.manual_seed(cfg.train.seed)
    planner = TemporalTrajectoryPlanner(planner_params(cfg))
    if not args.fresh:
        planner.load_state_dict(model.planner.state_dict())
    opt = torch.optim.AdamW(planner.parameters(), lr=args.lr, weight_decay=cfg.train.weight_decay)
    print(f"{len(train_frames)} training / {len(val_frames)} val frames; ADE (m) chosen / oracle / CV")
    print("val before:", summary(play(planner, val_frames, cfg)[0]), flush=True)
    for epoch in range(1, args.epochs + 1):
        started = time.time()
        rows, l1 = play(planner, train_frames, cfg, opt)
        print(f"epoch {epoch} ({time.time() - started:.0f} s) train L1 {l1:.3f} | train {summary(rows)}")
        print(f"    val {summary(play(planner, val_frames, cfg)[0])}", flush=True)


if __name__ == "__main__":
    main()
