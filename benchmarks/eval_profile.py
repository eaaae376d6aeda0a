"""Where one evaluation of a checkpoint spends its CPU: inference with the encoder cache cold and warm
(and the image cache cold and warm), writing the prediction files, and each scoring block
(protocols, detection, tracking, planning, motion, segmentation, mapping) on its own.

    python benchmarks/eval_profile.py [--checkpoint tiny-synth-2] [--corrupt motion_blur:4 --frames bursts:4:10]
                                      [--cprofile OUT.txt]

CPU time is `time.process_time()` (every thread of this process: torch's intra-op threads and the JPEG
decode threads), the steady number on a shared machine; wall time and the load average are printed
beside it. With --cprofile the cold inference pass also runs under cProfile and the top functions
(cumulative) go to OUT.txt.
"""
from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import torch


@contextmanager
def phase(name: str, rows: list):
    c0, w0 = time.process_time(), time.monotonic()
    yield
    rows.append((name, time.process_time() - c0, time.monotonic() - w0))
    print(f"{name:<34} cpu {rows[-1][1]:7.2f} s  wall {rows[-1][2]:7.2f} s  load {os.getloadavg()[0]:.1f}", flush=True)


def main() -> None:
    from rctad.evaluation.grid_spec import GridSpec
    from rctad.evaluation.predictions import write_predictions
    from rctad.evaluation.runner import _run_model
    from rctad.runtime.model_io import load_model_for_eval
    from rctad.model.params import grid_of
    from rctad.pipeline import build_eval_stream, ensure_dataroot, split_records
    from rctad.runtime.encoder_cache import shared_encoder_outputs
    from rctad.zoo import resolve_checkpoint

    ap = argparse.ArgumentParser()
    ap.add_argument("--checkpoint", default="tiny-synth-2")
    ap.add_argument("--corrupt", default=None, help="TYPE:SEVERITY, e.g. motion_blur:4")
    ap.add_argument("--frames", default="bursts:4:10")
    ap.add_argument("--cprofile", default=None)
    ap.add_argument("--samples", type=int, default=0, help="infer the first N val samples only (0: all; no scoring)")
    ap.add_argument("--predictions", default=None, help="score this predictions/ folder instead of inferring")
    args = ap.parse_args()
    print(f"torch threads {torch.get_num_threads()}, cores {os.cpu_count()}")
    rows: list = []
    dev = torch.device("cpu")
    with phase("load model and records", rows):
        ckpt = resolve_checkpoint(args.checkpoint).path
        model, cfg = load_model_for_eval(ckpt, {}, dev)
        cfg, root = ensure_dataroot(cfg)
        records = split_records(cfg, root, cfg.data.val_split)
        if args.samples:
            records = records[:args.samples]
    schedule = None
    if args.corrupt:
        name, _, sev = args.corrupt.partition(":")
        schedule = GridSpec(args.corrupt, (int(sev),), frames=args.frames).schedule(name, int(sev), 0)

    def infer(m):
        torch.manual_seed(0)
        return _run_model(m, build_eval_stream(cfg, root, records, corruption=schedule), dev)

    if args.predictions:
        return score(Path(args.predictions), records, cfg, root, rows)
    with shared_encoder_outputs():
        prof = cProfile.Profile() if args.cprofile else None
        with phase("inference, both caches cold", rows):
            if prof:
                prof.enable()
            preds = infer(model)
            if prof:
                prof.disable()
        with phase("inference, both caches warm", rows):
            infer(model)
        off, _ = load_model_for_eval(ckpt, {"rca.enabled": False}, dev)
        with phase("inference RCA off, caches warm", rows):
            infer(off)
    if prof:
        buf = io.StringIO()
        pstats.Stats(prof, stream=buf).sort_stats("cumulative").print_stats(40)
        Path(args.cprofile).write_text(buf.getvalue())
    if args.samples:
        return total(rows)
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        with phase("write prediction files", rows):
            write_predictions(d, preds, records, grid=grid_of(cfg))
        score(d, records, cfg, root, rows)


def score(d: Path, records, cfg, root, rows: list) -> None:
    from rctad.evaluation import tasks
    from rctad.evaluation.protocols.scoring import score_protocols
    r, v, s = str(root), cfg.data.version, cfg.data.val_split
    with phase("score: protocols (vad) + input checks", rows):
        score_protocols(d, records, r, v, ("vad",))
    ctx = tasks.ScoringContext(d, list(records), r, v, s)
    for task in tasks.TASKS:   # each task of the table (rctad/evaluation/tasks.py): read its file, score it
        with phase(f"score: {task.name}", rows):
            task.score_folder(ctx)
    total(rows)


def total(rows: list) -> None:
    print(f"{'total':<34} cpu {sum(x[1] for x in rows):7.2f} s  wall {sum(x[2] for x in rows):7.2f} s")


if __name__ == "__main__":
    main()
