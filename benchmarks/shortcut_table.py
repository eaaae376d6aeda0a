"""The ego-status shortcut on a dataroot (docs/protocols.md, "The hard split"): L2 and collisions of
constant velocity, the ego-status MLP (`rctad baseline ego-mlp`, fitted on the train split) and the GT
plan itself, on all val frames and on the hard ones, in our ego-frame planning protocol
(rctad.evaluation.planning, VAD / ST-P3 reduction). Prints a markdown table.

    python benchmarks/shortcut_table.py [--dataroot D] [--version V] [--steps 2000] [--train-split S --val-split S]
"""
from __future__ import annotations

import argparse
from collections import Counter

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dataroot", default="")
    ap.add_argument("--version", default="v1.0-mini")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--train-split", default=None, help="default: the config's (mini_train on the embedded set)")
    ap.add_argument("--val-split", default=None)
    args = ap.parse_args()
    import torch
    from rctad.baselines import ego_mlp
    from rctad.config import build_config
    from rctad.evaluation import planning
    from rctad.evaluation.subsets import continuation_errors_3s, hard_frames
    from rctad.pipeline import ensure_dataroot, split_records

    sets = {"data.version": args.version, **({"data.dataroot": args.dataroot} if args.dataroot else {})}
    cfg, root = ensure_dataroot(build_config("tiny", overrides=sets))
    torch.set_num_threads(1)
    train = split_records(cfg, root, args.train_split or cfg.data.train_split)
    val = split_records(cfg, root, args.val_split or cfg.data.val_split)
    net = ego_mlp.fit(train, steps=args.steps, seed=0)
    mlp = ego_mlp.predict(net, val)
    gt = {r.token: r.ego_future for r in val}
    hard = hard_frames(val)
    print(f"dataroot {root}: train hard {len(hard_frames(train))} / {len(train)}, val hard {len(hard)} / {len(val)}")
    errs = [min(e) for e in (continuation_errors_3s(r) for r in val) if e is not None]
    print(f"val min(constant velocity, constant acceleration) 3 s error: median {np.median(errs):.2f} m, max {max(errs):.2f} m")
    print("| planner | frames | L2 1s | L2 2s | L2 3s | L2 avg | collision avg % |")
    print("|---|---|---|---|---|---|---|")
    for name, recs in (("all", val), ("hard", [r for r in val if r.token in hard])):
        for label, plans in (("ego-status MLP", mlp), ("GT plan", gt)):
            res = planning.evaluate_planning(recs, plans).to_dict()
            _row(label, name, res["num_samples"], res["L2"], res["collision"])
            if label == "GT plan":
                cv = res["baseline_cv"]
                _row("constant velocity", name, res["num_samples"], cv["L2"], cv.get("collision"))


def _row(label, frames, n, l2, col) -> None:
    c = f"{col['avg']:.2f}" if col else "-"
    print(f"| {label} | {frames} ({n}) | {l2['1s']:.3f} | {l2['2s']:.3f} | {l2['3s']:.3f} | {l2['avg']:.3f} | {c} |")


if __name__ == "__main__":
    main()
