"""Export speed: camera images per second that `rctad corrupt export` writes at 1600x900, for each
of the 8 nuScenes-C types at each level (decode, corrupt, JPEG encode, write; links for clean ones).

    python benchmarks/export_speed.py [--dataroot D --version V --split S] [--samples 4]
                                      [--types nuscenes-c] [--levels easy,mid,hard] [--json out.json]

Without --dataroot a synthetic set of one scene with --samples key frames (6 cameras each) is
written at 1600x900 into a temp folder first (not timed). Each (type, level) is exported into a
fresh temp folder and timed end to end; the table gives images / s, wall ms / image and CPU ms / image (the process's CPU time, all its
threads; on a shared machine the wall time grows with the load, the CPU time much less). Whatever cores
the machine has are used as the export uses them (one process; OpenCV may thread). RoboBEV's own
note for building nuScenes-C is "might take several days" (docs/CREATE.md). Run by hand on a quiet
machine, never as a test.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path


def _dataroot(args, tmp: Path) -> tuple[Path, str, str]:
    if args.dataroot:
        return Path(args.dataroot), args.version, args.split
    from rctad.synth import write_dataset
    root = tmp / "synth"
    print(f"writing a 1600x900 synthetic set of {args.samples} key frames (not timed) ...", flush=True)
    write_dataset(root, scenes=2, samples_per_scene=args.samples, image_hw=(900, 1600), seed=0,
                  version="v1.0-mini", workers=1)
    return root, "v1.0-mini", "synth_val"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataroot")
    p.add_argument("--version", default="v1.0-trainval")
    p.add_argument("--split", default="val")
    p.add_argument("--samples", type=int, default=4, help="key frames of the synthetic scene (without --dataroot)")
    p.add_argument("--types", default="nuscenes-c")
    p.add_argument("--levels", default="easy,mid,hard")
    p.add_argument("--warmup", action="store_true", help="export one level once before timing (opens the devkit, fills caches)")
    p.add_argument("--json", help="also write the results here")
    args = p.parse_args(argv)

    from rctad.corrupt_export import ExportRequest, run_export
    from rctad.corruptions import nuscenes_c
    from rctad.utils.io import atomic_write_json

    types = nuscenes_c.FOLDERS if args.types == "nuscenes-c" else tuple(args.types.split(","))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        root, version, split = _dataroot(args, Path(tmp))
        if args.warmup:
            run_export(ExportRequest(str(root), version, split, str(Path(tmp) / "warmup"), "CameraCrash", "easy"))
        for t in types:
            for level in args.levels.split(","):
                out, count = Path(tmp) / f"out-{t}-{level}", [0]
                start, cpu0 = time.perf_counter(), time.process_time()
                run_export(ExportRequest(str(root), version, split, str(out), t, level),
                           progress=lambda n: count.__setitem__(0, count[0] + n))
                wall, cpu = time.perf_counter() - start, time.process_time() - cpu0
                rows.append({"type": t, "level": level, "images": count[0], "wall_s": round(wall, 3),
                             "cpu_s": round(cpu, 3), "images_per_s": round(count[0] / wall, 2),
                             "ms_per_image": round(1e3 * wall / count[0], 1),
                             "cpu_ms_per_image": round(1e3 * cpu / count[0], 1)})
                print(f"{t:<12} {level:<5} {count[0]:>6} images  {rows[-1]['images_per_s']:>8.2f} img/s  "
                      f"{rows[-1]['ms_per_image']:>7.1f} ms/img  {rows[-1]['cpu_ms_per_image']:>7.1f} CPU ms/img",
                      flush=True)
    if args.json:
        atomic_write_json(Path(args.json), {"cpus": os.cpu_count(), "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
