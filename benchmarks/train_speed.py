"""Training steps/s: the tiny preset on CPU, and (where a GPU is there) the t preset with AMP and its
peak memory, on real frames of a nuScenes-format dataroot.

    python benchmarks/train_speed.py [--dataroot D] [--presets tiny t] [--steps 10] [--batch 1]
                                     [--set data.bev_hw=100,100 ...]

Without --dataroot it uses the embedded synthetic set (written first if absent). Each preset: one
warm-up step, then `--steps` timed optimiser steps of `rctad.train.loop` exactly as `rctad train`
runs them (stage 2: every loss term), the device synchronised before the clock is read.
"""
from __future__ import annotations

import argparse
import time

import torch

from rctad.config import build_config, parse_sets
from rctad.model import build_model
from rctad.pipeline import build_train_stream, ensure_dataroot
from rctad.runtime.distributed import DistInfo
from rctad.train.loop import StageStatus, _amp_settings, _optimiser_step
from rctad.train.optim import build_optimizer, build_scheduler


def measure(preset: str, dataroot: str | None, steps: int, batch: int, device: torch.device,
            extra_sets: list[str] = ()) -> dict:
    sets: dict = {"train.batch_size": batch, "train.stage": 2, **parse_sets(extra_sets)}
    if dataroot:
        sets["data.dataroot"] = dataroot
    else:  # the embedded synthetic (mini-format) set, for every preset
        sets.update({"data.version": "v1.0-mini", "data.train_split": "mini_train", "data.val_split": "mini_val"})
    cfg = build_config(preset, overrides=sets)
    cfg, root = ensure_dataroot(cfg, announce=True)
    stream = build_train_stream(cfg, root)
    model = build_model(cfg).to(device).train()
    opt = build_optimizer(model, cfg.train)
    sched = build_scheduler(opt, steps + 1, 0)
    use_amp, dtype = _amp_settings(cfg, device)
    scaler = torch.amp.GradScaler("cuda", enabled=use_amp and dtype == torch.float16)
    info, status, state = DistInfo(device=device), StageStatus(stage=2), model.init_state(batch)
    args = (model, model, stream, None, opt, sched, scaler, cfg, info, use_amp, dtype, status, None, None)

    def step(state):
        _, state = _optimiser_step(*args[:3], state, *args[4:])
        return state

    state = step(state)
    if device.type == "cuda":
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
    t0 = time.perf_counter()
    for _ in range(steps):
        state = step(state)
    if device.type == "cuda":
        torch.cuda.synchronize()
    dt = (time.perf_counter() - t0) / steps
    peak = torch.cuda.max_memory_allocated() / 2**30 if device.type == "cuda" else None
    return {"preset": preset, "device": str(device), "amp": use_amp, "batch": batch, "s_per_step": dt,
            "steps_per_s": 1 / dt, "peak_GB": peak}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dataroot", default=None)
    ap.add_argument("--presets", nargs="+", default=None)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--set", dest="sets", action="append", default=[], help="config override, repeatable")
    args = ap.parse_args()
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    presets = args.presets or (["tiny", "t"] if device.type == "cuda" else ["tiny"])
    print(f"threads: {torch.get_num_threads()}, device: {device}, overrides: {args.sets or 'none'}")
    for p in presets:
        r = measure(p, args.dataroot, args.steps, args.batch, device, args.sets)
        peak = "-" if r["peak_GB"] is None else f"{r['peak_GB']:.2f} GB"
        print(f"{r['preset']:>5} batch {r['batch']} amp={r['amp']}: {r['s_per_step'] * 1e3:.0f} ms/step, "
              f"{r['steps_per_s']:.2f} steps/s, peak memory {peak}")


if __name__ == "__main__":
    main()
