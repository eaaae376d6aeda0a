"""Speed of every corruption type on one 1600x900 image at severity 3, one core, median of runs.

    python benchmarks/corruptions.py [--repeats 15] [--ic-python /tmp/icvenv/bin/python]
                                     [--sheet /tmp/sheet.png]

With --ic-python (an interpreter of a throwaway venv holding the `imagecorruptions` package; never
install it into the project's venv) the types it shares are timed in the same run on the same
image, in a child process pinned to the same core, and the table gets their ratio. --sheet writes a
contact sheet of the synthetic street image used here. Run by hand, never as a test.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np

from rctad.corruptions import TYPES, contact_sheet, corrupt
from rctad.corruptions.io import write_image

# our name -> imagecorruptions name, for the types both have
SHARED = {"gaussian_blur": "gaussian_blur", "motion_blur": "motion_blur", "defocus_blur": "defocus_blur",
          "brightness": "brightness", "contrast": "contrast", "gaussian_noise": "gaussian_noise",
          "shot_noise": "shot_noise", "impulse_noise": "impulse_noise", "fog": "fog", "snow": "snow"}

_IC_SCRIPT = r"""
import json, sys, time, warnings
import numpy as np
warnings.filterwarnings("ignore")
from imagecorruptions import corrupt
img = np.load(sys.argv[1])[:, :, ::-1].copy()  # the package works on RGB
repeats = int(sys.argv[2]); out = {}
for name in sys.argv[3:]:
    try:
        corrupt(img, corruption_name=name, severity=3)
        ts = []
        for _ in range(repeats):
            t = time.perf_counter(); corrupt(img, corruption_name=name, severity=3); ts.append(time.perf_counter() - t)
        out[name] = float(np.median(ts)) * 1e3
    except Exception as err:  # the 2020 release breaks on current libraries for some types
        out[name] = f"{type(err).__name__}: {str(err)[:60]}"
print(json.dumps(out))
"""


def street_image(width: int = 1600, height: int = 900, seed: int = 0) -> np.ndarray:
    """A synthetic street view (sky, buildings with windows, road, lane marks, cars, poles). BGR"""
    rng = np.random.default_rng(seed)
    img = np.zeros((height, width, 3), np.uint8)
    horizon = int(height * 0.45)
    sky = np.linspace(0, 1, horizon)[:, None, None] * np.array([-60, -40, -10]) + np.array([235, 200, 160])
    img[:horizon] = sky.astype(np.uint8)
    x = 0
    while x < width:  # buildings
        bw, bh = int(rng.integers(width // 12, width // 5)), int(rng.integers(height // 8, int(height * 0.4)))
        colour = [int(v) for v in rng.integers(60, 200, 3)]
        cv2.rectangle(img, (x, horizon - bh), (x + bw, horizon), colour, -1)
        for wy in range(horizon - bh + 10, horizon - 20, max(8, height // 30)):
            for wx in range(x + 8, x + bw - 12, max(10, width // 60)):
                shade = [min(255, c + 50) for c in colour] if rng.random() < 0.3 else [c // 2 for c in colour]
                cv2.rectangle(img, (wx, wy), (wx + width // 160, wy + height // 60), shade, -1)
        x += bw + int(rng.integers(0, width // 40))
    cv2.rectangle(img, (0, horizon), (width, height), (80, 82, 85), -1)  # road
    vp = (width // 2, horizon)
    for side in (-1, 1):  # kerbs and lane marks in perspective
        cv2.line(img, vp, (width // 2 + side * width, height), (200, 200, 200), max(2, width // 200), cv2.LINE_AA)
        for t in np.linspace(0.1, 1.0, 9):
            p0 = (int(vp[0] + side * 0.35 * width * t), int(horizon + (height - horizon) * t))
            p1 = (int(vp[0] + side * 0.35 * width * (t + 0.05)), int(horizon + (height - horizon) * (t + 0.05)))
            cv2.line(img, p0, p1, (240, 240, 240), max(2, int(width / 150 * t)), cv2.LINE_AA)
    for _ in range(5):  # cars
        t = rng.uniform(0.15, 0.8)
        cw, ch = int(width * 0.12 * t + 10), int(height * 0.08 * t + 6)
        cx, cy = int(rng.uniform(0.1, 0.9) * width), int(horizon + (height - horizon) * t)
        colour = [int(v) for v in rng.integers(20, 230, 3)]
        cv2.rectangle(img, (cx - cw // 2, cy - ch), (cx + cw // 2, cy), colour, -1)
        cv2.rectangle(img, (cx - cw // 3, cy - ch - ch // 2), (cx + cw // 3, cy - ch), [c // 2 for c in colour], -1)
        for wx in (cx - cw // 3, cx + cw // 3):
            cv2.circle(img, (wx, cy), max(2, ch // 4), (15, 15, 15), -1, cv2.LINE_AA)
    for px in rng.uniform(0, width, 6):  # poles
        cv2.line(img, (int(px), horizon - height // 5), (int(px), horizon + height // 20), (40, 40, 40), max(2, width // 300))
    texture = rng.normal(0, 6, (height, width, 1))
    return np.clip(img.astype(np.float32) + cv2.GaussianBlur(texture, (0, 0), 1.0)[..., None], 0, 255).astype(np.uint8)


def time_ours(image: np.ndarray, repeats: int) -> dict:
    previous = np.roll(image, 40, axis=1)
    out = {}
    for name in TYPES:
        corrupt(image, name, 3, seed=0, previous=previous)  # warm-up (lazy tables)
        ts = []
        for k in range(repeats):
            t = time.perf_counter()
            corrupt(image, name, 3, seed=k, previous=previous)
            ts.append(time.perf_counter() - t)
        out[name] = float(np.median(ts)) * 1e3
    return out


def time_imagecorruptions(python: str, image: np.ndarray, repeats: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "image.npy")
        np.save(path, image)
        env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
        res = subprocess.run([python, "-c", _IC_SCRIPT, path, str(repeats), *SHARED.values()],
                             capture_output=True, text=True, env=env, check=False)
    if res.returncode != 0:
        raise SystemExit(f"imagecorruptions run failed:\n{res.stderr[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--ic-python", default=None, help="python of a venv with imagecorruptions installed")
    ap.add_argument("--sheet", default=None, help="write a contact sheet of the benchmark image here")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core, children inherit it
    image = street_image()
    if args.sheet:
        write_image(args.sheet, contact_sheet(image, previous=np.roll(image, 60, axis=1)))
        print(f"wrote {args.sheet}")
    ours = time_ours(image, args.repeats)
    theirs = time_imagecorruptions(args.ic_python, image, max(3, args.repeats // 3)) if args.ic_python else {}
    print(f"1600x900, severity 3, median of {args.repeats} runs (imagecorruptions: {max(3, args.repeats // 3)}), "
          f"one core, cv2 {cv2.__version__}, numpy {np.__version__}")
    print(f"| {'type':16s} | {'ours ms':>8s} | {'imagecorruptions ms':>20s} | {'ratio':>6s} |")
    print(f"|{'-' * 18}|{'-' * 10}:|{'-' * 22}:|{'-' * 8}:|")
    ratios = []
    for name, ms in ours.items():
        other = theirs.get(SHARED.get(name, ""), None)
        if isinstance(other, float):
            ratios.append(other / ms)
            cell, ratio = f"{other:.1f}", f"{other / ms:.1f}x"
        else:
            cell, ratio = ("-" if other is None else str(other)[:20]), ""
        print(f"| {name:16s} | {ms:8.1f} | {cell:>20s} | {ratio:>6s} |")
    print(f"slowest type: {max(ours, key=ours.get)} {max(ours.values()):.1f} ms (target < 40 ms)")
    if ratios:
        print(f"median speed-up over {len(ratios)} shared types that ran: {np.median(ratios):.1f}x (target >= 5x)")


if __name__ == "__main__":
    sys.exit(main())
