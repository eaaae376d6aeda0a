"""Time to write the synthetic nuScenes-format set (target: the default set within 2 minutes on 2 cores).

Usage: python benchmarks/synth.py [--out DIR] [--scenes 10] [--samples-per-scene 40] [--image-size 900x1600]
       [--workers 2] [--seed 0]
Prints wall time, CPU time of this process and its children, and per-image throughput.
"""
from __future__ import annotations

import argparse
import os
import resource
import shutil
import tempfile
import time


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="")
    ap.add_argument("--scenes", type=int, default=10)
    ap.add_argument("--samples-per-scene", type=int, default=40)
    ap.add_argument("--image-size", default="900x1600")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    from rctad.synth import read_summary, write_dataset

    h, w = (int(v) for v in args.image_size.split("x"))
    tmp = None
    out = args.out
    if not out:
        tmp = tempfile.mkdtemp(prefix="synth-bench-")
        out = os.path.join(tmp, "set")
    t0 = time.time()
    root = write_dataset(out, scenes=args.scenes, samples_per_scene=args.samples_per_scene, image_hw=(h, w),
                         seed=args.seed, workers=args.workers, overwrite=True)
    wall = time.time() - t0
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime
    images = args.scenes * args.samples_per_scene * 6
    s = read_summary(root)
    print(f"synth: {args.scenes} scenes x {args.samples_per_scene} samples x 6 cameras at {h}x{w}, "
          f"workers={args.workers}: wall {wall:.1f} s, cpu {cpu:.1f} s, {images / wall:.1f} images/s; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cpus")
    print(f"boxes per class: {s['boxes_per_class']}")
    print(f"commands: {s['commands']}")
    if tmp:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
