"""Wall time of a full clean `rctad eval` of the tiny preset on the synthetic set, devkit included,
and how it grows with the number of samples (val split, then the 4x larger train split).

    python benchmarks/eval_time.py [--checkpoint C] [--splits mini_val mini_train]

Without --checkpoint it saves a freshly initialised tiny model as a checkpoint (timing only: with
untrained weights RCA takes its longest path, the meta-update, on every frame).
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch

from rctad.config import build_config
from rctad.evaluation.request import EvalRequest
from rctad.evaluation.runner import evaluate
from rctad.model import build_model
from rctad.runtime import checkpoint as ckpt_io


def fresh_checkpoint(path: Path) -> Path:
    cfg = build_config("tiny")
    torch.manual_seed(0)
    model = build_model(cfg)
    return ckpt_io.atomic_save({"format_version": ckpt_io.FORMAT_VERSION, "config": cfg.to_dict(),
                                "model": model.state_dict(), "stage": 2, "step": 0}, path)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--splits", nargs="+", default=["mini_val", "mini_train"])
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = Path(args.checkpoint) if args.checkpoint else fresh_checkpoint(Path(tmp) / "fresh.pt")
        print(f"threads: {torch.get_num_threads()}")
        for split in args.splits:
            t0 = time.perf_counter()
            m = evaluate(EvalRequest(checkpoint=ckpt, out=Path(tmp) / split, split=split))
            dt = time.perf_counter() - t0
            n = m["planning"]["num_samples"] if m.get("planning") and "num_samples" in m["planning"] else None
            rows = sum(1 for _ in open(Path(tmp) / split / "reliability.csv")) - 1
            print(f"{split:>12}: {rows} samples, {dt:.1f} s wall ({dt / rows * 1e3:.0f} ms/sample, devkit included)"
                  + ("" if n is None else f", {n} with a full planning horizon"))


if __name__ == "__main__":
    main()
