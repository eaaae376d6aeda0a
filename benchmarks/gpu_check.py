"""The prepared GPU check of issue 23 (docs/gpu.md): the CUDA / AMP paths that CPU tests cannot run.

On one GPU with the t preset and train.amp: a few training steps, the same run killed mid-way with
SIGKILL and resumed (weights compared with the uninterrupted run: on CUDA not bit-identical, see
docs/gpu.md), an evaluation of the few val samples, and `rctad bench` in fp32 and AMP. It writes a
small synthetic dataset first (3 scenes x 8 samples), prints one table and exits non-zero when a step
failed. Under 8 minutes on an H100 (budgeted, not yet measured on one: see docs/gpu.md).

    python benchmarks/gpu_check.py                                   # cuda, preset t, 20 steps
    python benchmarks/gpu_check.py --device cpu --preset tiny --steps 2   # CPU smoke run of the script
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

SMALL = {"data.image_hw": "64,176", "data.bev_hw": "16,16", "model.num_queries": 20, "model.num_map_queries": 8,
         "model.decoder_layers": 1, "model.max_instances": 16}   # the CPU smoke mode only (tests/conftest.py)


def _cli(args: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rctad", *args], capture_output=True, text=True, **kw)


def _sets(overrides: dict) -> list[str]:
    """Config overrides as the `--set key=value` arguments of the `rctad` command line this script drives."""
    return [x for key, value in overrides.items() for x in ("--set", f"{key}={value}")]


def _timed(rows: list, name: str, fn):
    t0 = time.monotonic()
    try:
        detail = fn()
        rows.append((name, "ok", time.monotonic() - t0, detail))
    except Exception as err:  # one failing step must not hide the others
        rows.append((name, "FAILED", time.monotonic() - t0, f"{type(err).__name__}: {str(err)[-300:]}"))


def _kill_and_resume(common: list[str], run: Path, steps: int) -> str:
    from rctad.runtime.checkpoint import load_checkpoint
    proc = subprocess.Popen([sys.executable, "-m", "rctad", "train", *common, "--out", str(run)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    killed_at = None
    while proc.poll() is None:
        last = run / "last.pt"
        if last.exists():
            try:
                step = load_checkpoint(last)["step"]   # last.pt is written every steps // 2 steps
                if step >= max(1, steps // 2):
                    proc.send_signal(signal.SIGKILL)
                    killed_at = step
            except Exception:   # caught mid-rename: try again
                pass
        time.sleep(0.05)
    if killed_at is None and proc.returncode != 0:
        raise RuntimeError(f"training failed: {proc.stderr.read()[-300:]}")
    res = _cli(["train", *common, "--out", str(run), "--resume"])
    if res.returncode != 0:
        raise RuntimeError(f"resume failed: {res.stderr[-300:]}")
    return f"killed at step {killed_at}" if killed_at is not None else "finished before the kill; resumed at the end"


def _weights_diff(a: Path, b: Path) -> str:
    from rctad.runtime.checkpoint import load_checkpoint
    wa, wb = load_checkpoint(a)["model"], load_checkpoint(b)["model"]
    diff = max(float((wa[k].double() - wb[k].double()).abs().max()) for k in wa if wa[k].is_floating_point())
    return f"max |w_resumed - w_full| = {diff:.3g}" + (" (bit-identical)" if diff == 0 else "")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--preset", default="t")
    ap.add_argument("--steps", type=int, default=20, help="training steps per stage")
    ap.add_argument("--out", default="runs/gpu_check")
    args = ap.parse_args()
    out = Path(args.out).absolute()
    out.mkdir(parents=True, exist_ok=True)
    from rctad.synth import write_dataset
    dataroot = write_dataset(out / "data", scenes=3, samples_per_scene=8, image_hw=(180, 320), seed=0,
                             workers=1, overwrite=True)
    # on a GPU: the preset's real model and input size; on the CPU the small model, with CPU bf16 autocast so
    # that the smoke run takes the AMP training path too
    small = {**SMALL, "train.amp_cpu": "true"} if args.device == "cpu" else {}
    common = ["--preset", args.preset, "--device", args.device, *_sets({
        **small, "train.warmup_steps": 2, "train.log_every": 1, "data.dataroot": dataroot,
        "data.train_split": "synth_train", "data.val_split": "synth_val", "train.stage1_steps": args.steps,
        "train.stage2_steps": args.steps, "train.ckpt_every": max(1, args.steps // 2), "train.amp": "true"})]
    rows: list = []
    full, killed = out / "train_full", out / "train_killed"

    def train_full():
        res = _cli(["train", *common, "--out", str(full)])
        if res.returncode != 0:
            raise RuntimeError(res.stderr[-300:])
        summary = json.loads((full / "summary.json").read_text())
        return f"{args.steps}+{args.steps} steps, last total loss {summary['last_losses'].get('total', float('nan')):.3f}"
    _timed(rows, "train (AMP)", train_full)
    _timed(rows, "kill + resume", lambda: _kill_and_resume(common, killed, args.steps))
    _timed(rows, "resumed vs full", lambda: _weights_diff(full / "final.pt", killed / "final.pt"))

    def evaluate():
        res = _cli(["eval", "-c", str(full / "final.pt"), "--device", args.device, "--out", str(out / "eval")])
        if res.returncode != 0:
            raise RuntimeError(res.stderr[-300:])
        m = json.loads((out / "eval" / "metrics.json").read_text())
        return f"NDS {m['detection']['NDS']:.3f}, L2 {m['planning']['L2']['avg']:.2f} m (few samples: a smoke value)"
    _timed(rows, "eval", evaluate)
    for prec in ("fp32", "amp"):
        def bench(prec=prec):
            res = _cli(["bench", "-c", str(full / "final.pt"), "--device", args.device, "--precision", prec,
                        "--iters", "10", "--out", str(out / f"bench_{prec}")])
            if res.returncode != 0:
                raise RuntimeError(res.stderr[-300:])
            return res.stdout.strip().splitlines()[-1]
        _timed(rows, f"bench {prec}", bench)
    print(f"\ngpu_check: device {args.device}, preset {args.preset}, {args.steps} steps per stage")
    print(f"| {'step':<16} | {'result':<6} | {'s':>6} | detail")
    print(f"|{'-' * 18}|{'-' * 8}|{'-' * 8}|{'-' * 40}")
    for name, res, sec, detail in rows:
        print(f"| {name:<16} | {res:<6} | {sec:6.1f} | {detail}")
    return 0 if all(r[1] == "ok" for r in rows) else 1


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    sys.exit(main())
