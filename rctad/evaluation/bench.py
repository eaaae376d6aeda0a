"""`rctad bench`: Table X for a checkpoint (parameters, GFLOPs, latency, FPS, peak memory, device).

Protocol (metrics.md, Table X): batch size 1, warm-up iterations first, the mean over many frames,
the device synchronised before the clock is read; all six images count as one frame. The frames
are real ones: the first frames of the val split, played in order with the temporal state carried,
so RCA, the tracker and the planner do their per-frame work. `precision`: "fp32" (no autocast, the
default) or "amp" (autocast in the device's native dtype, rctad.runtime.precision: bf16 on CPUs and
Ampere or later GPUs, fp16 before); the precision measured is recorded as `runtime.precision`.
"""
from __future__ import annotations

import contextlib
import itertools
from pathlib import Path

import torch

from rctad.config import to_toml
from rctad.utils.io import atomic_write_json, atomic_write_text


PRECISIONS = ("fp32", "amp")


def run_bench(checkpoint: str | Path, out: str | Path, *, iters: int = 20, warmup: int = 3,
              device: str = "auto", overrides: dict | None = None, flops: bool = True,
              precision: str = "fp32", overwrite: bool = False) -> dict:
    """Time (and count the FLOPs of) one frame of inference; the run (config.toml, metrics.json) is
    written as one unit into `out` (rctad.utils.rundir), an existing run refused unless `overwrite`."""
    from rctad.evaluation.results import RunMetrics
    from rctad.runtime.model_io import load_model_for_eval
    from rctad.evaluation.runtime import count_flops, profile
    from rctad.pipeline import build_eval_stream, ensure_dataroot, split_records
    from rctad.errors import UserError
    from rctad.runtime.distributed import init_distributed, to_device
    from rctad.runtime.precision import autocast_dtype, precision_name

    from rctad.utils.io import check_writable_dir
    from rctad.utils.rundir import check_run_target, run_directory

    if precision not in PRECISIONS:
        raise UserError(f"--precision '{precision}' is not one of {', '.join(PRECISIONS)}")
    if iters < 1 or warmup < 0:   # checked before the dataset is written or the model loads
        raise UserError(f"--iters must be >= 1 and --warmup >= 0 (got {iters} and {warmup})")
    check_writable_dir(Path(out), "--out")
    check_run_target(out, overwrite)
    info = init_distributed(device)
    dtype = autocast_dtype(info.device) if precision == "amp" else None
    model, cfg = load_model_for_eval(Path(checkpoint), dict(overrides or {}), info.device)
    cfg, dataroot = ensure_dataroot(cfg, announce=True)
    records = split_records(cfg, dataroot, cfg.data.val_split)
    stream = build_eval_stream(cfg, dataroot, records, batch_size=1, corruption=None, seed=0, rank=0, world=1)
    frames = [to_device(b, info.device) for b in itertools.islice(stream, max(1, warmup + iters))]
    state = {"s": model.init_state(1), "i": 0}

    def step():
        batch = frames[state["i"] % len(frames)]
        state["i"] += 1
        with torch.no_grad() if torch.is_grad_enabled() and not counting["on"] else contextlib.nullcontext(), \
                torch.autocast(info.device.type, dtype=dtype or torch.float32, enabled=dtype is not None):
            _, state["s"] = model(batch, state["s"])

    counting = {"on": True}  # FLOPs of one frame (the scene's first) are counted with grad mode on
    total = count_flops(step) if flops else None
    gflops = None if total is None else total / 1e9
    counting["on"] = False
    state["s"], state["i"] = model.init_state(1), 0
    result = profile(step, model, info.device, warmup=warmup, iters=iters, flops=False)
    result.GFLOPs = gflops
    result.precision = precision_name(dtype)
    metrics = RunMetrics(scored=False, runtime=result.to_dict(),
                         run={"name": Path(out).name, "checkpoint": str(checkpoint), "preset": cfg.preset,
                              "backbone": f"R{cfg.model.backbone_depth}", "input_hw": list(cfg.data.image_hw),
                              "device": result.device, "batch_size": 1}).to_dict()
    with run_directory(out, overwrite) as staging:
        atomic_write_text(staging / "config.toml", to_toml(cfg))
        atomic_write_json(staging / "metrics.json", metrics)
    return metrics



def run_bench_fresh(checkpoint: str | Path, out: str | Path, *, iters: int, device: str = "auto",
                    overrides: dict | None = None, overwrite: bool = False) -> dict:
    """`run_bench` in a fresh `python -m rctad bench` process, so that Table X's CPU peak memory (the
    process's peak RSS) is the model's with its inputs and the runtime, not a caller's caches (the
    demo's grids hold several GB of decoded images and encoder outputs)."""
    import json
    import subprocess
    import sys

    from rctad.errors import UserError

    cmd = [sys.executable, "-m", "rctad", "bench", "--checkpoint", str(checkpoint), "--out", str(out),
           "--iters", str(iters), "--device", device]
    for key, value in (overrides or {}).items():
        cmd += ["--set", f"{key}={value}"]
    if overwrite:
        cmd.append("--overwrite")
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["no output"]
        raise UserError(f"rctad bench (a fresh process) failed with exit status {done.returncode}: {tail[0]}")
    return json.loads((Path(out) / "metrics.json").read_text())
