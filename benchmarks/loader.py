"""Loader throughput: frames (six images each) per second for the tiny and t presets.

    python benchmarks/loader.py [--dataroot D --version V --split S] [--frames 60] [--workers 0 1 2]

Without --dataroot it writes a small synthetic set at the nuScenes size (1600x900 JPEGs) with
`rctad.synth.write_dataset` into a temp folder. Each measurement streams whole scenes with batch size
B = max(1, workers) (one worker per stream) through `SceneStreamLoader` (decode, resize, crop, normalise, collate) after a warm-up frame, and
reports the median of three runs, plus the process CPU time per frame (one core, one thread: a
figure that a busy shared machine distorts less than wall time). Record building is not timed.
"""
from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from rctad.config import DataConfig, build_config
from rctad.data.build import load_records
from rctad.data.loader import SceneStreamLoader


def frames_per_second(records, root, image_hw, workers: int, frames: int, threads: int | None) -> float:
    """Frames/s with B = max(1, workers) streams (one worker per stream), counting valid slots."""
    batch = max(1, workers)
    loader = SceneStreamLoader(records, root, image_hw, batch, shuffle=False, num_workers=workers, decode_threads=threads)
    it = iter(loader)
    next(it)  # warm-up: worker start, first decode
    t0 = time.perf_counter()
    done = 0
    while done < frames:
        done += int(next(it)["valid"].sum())
    dt = time.perf_counter() - t0
    loader._close()
    return done / dt


def cpu_ms_per_frame(records, root, image_hw, frames: int) -> float:
    """Process CPU time per frame in-process, one decode thread: the cost on one uncontended core."""
    loader = SceneStreamLoader(records, root, image_hw, 1, shuffle=False, num_workers=0, decode_threads=1)
    it = iter(loader)
    next(it)
    t0 = time.process_time()
    for _ in range(frames):
        next(it)
    return (time.process_time() - t0) / frames * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataroot")
    ap.add_argument("--version", default="v1.0-mini")
    ap.add_argument("--split")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--workers", type=int, nargs="+", default=[0, 2])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 6], help="decode threads per frame (workers=0)")
    args = ap.parse_args()
    tmp = None
    root = args.dataroot
    split = args.split
    if root is None:
        from rctad.synth import write_dataset
        tmp = tempfile.TemporaryDirectory()
        t0 = time.perf_counter()
        root = write_dataset(Path(tmp.name) / "synth", scenes=2, samples_per_scene=max(20, args.frames // 2 + 4),
                             image_hw=(900, 1600), seed=0, version=args.version)
        print(f"wrote a 2-scene 1600x900 synthetic set in {time.perf_counter() - t0:.1f} s")
    if split is None:  # every scene of the set: the splits of splits.json, else mini_train + mini_val
        import json
        splits_file = Path(root) / args.version / "splits.json"
        splits = list(json.loads(splits_file.read_text())) if splits_file.is_file() else ["mini_train", "mini_val"]
    else:
        splits = [split]
    cfg = DataConfig(cache_dir=tmp.name if tmp else "")
    records = [r for s in splits for r in load_records(root, args.version, s, cfg)]
    print(f"load average {os.getloadavg()[0]:.1f}; {len(records)} records, stored images {records[0].image_hw[1]}x{records[0].image_hw[0]}, "
          f"{os.cpu_count()} CPUs, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}")
    frames = min(args.frames, len(records) - 4)
    for preset in ("tiny", "t"):
        hw = tuple(build_config(preset).data.image_hw)
        ms = cpu_ms_per_frame(records, root, hw, frames)
        print(f"preset {preset:4s} 6 x {hw[0]}x{hw[1]}  CPU {ms:5.1f} ms/frame on one core = {1e3 / ms:6.1f} frames/s per core")
        runs = [(w, t) for w in args.workers for t in (args.threads if w == 0 else [1])]
        for workers, threads in runs:
            fps = statistics.median(frames_per_second(records, root, hw, workers, frames, threads) for _ in range(3))
            print(f"preset {preset:4s} 6 x {hw[0]}x{hw[1]}  workers {workers}  decode threads {threads}: "
                  f"{fps:6.1f} frames/s")
    if tmp:
        tmp.cleanup()


if __name__ == "__main__":
    main()
