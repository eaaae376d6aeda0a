"""RCA overhead: frame time with RCA on over RCA off, measured in the same run, and the meta-update
iterations per frame on clean and on corrupted input.

    OMP_NUM_THREADS=2 python benchmarks/rca_overhead.py [--preset tiny] [--frames 12] [--checkpoint ckpt.pt]
        [--corruption gaussian_noise] [--device cpu] [--out result.json]

Both models share every weight (the RCA-off model loads the RCA-on state_dict minus RCA's own two small
modules); frames alternate between the two so that machine load affects both alike. Batch size 1, eval
mode, no gradient, one scene stream of street-like procedurally drawn frames (tests/_rca_images.py),
the device synchronised before each clock read. Without --checkpoint the weights are random, so the
reliability cues (and hence the iteration counts) describe an untrained model; pass a trained checkpoint
(a state_dict, or a dict with key "model") to measure a real one. Target ratio <= 1.15.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from _model_batches import CAM_YAWS, _cam_to_ego, ego_pose  # noqa: E402
from _rca_images import CORRUPTIONS, corrupt, normalise, street_frame  # noqa: E402

from rctad.config import build_config  # noqa: E402
from rctad.model import build_model  # noqa: E402
from rctad.utils.io import atomic_write_text  # noqa: E402


def make_batch(cfg, t: int, images: torch.Tensor, device) -> dict:
    h, w = cfg.data.image_hw
    k = torch.tensor([[w / 2 / np.tan(np.radians(35)), 0.0, w / 2], [0.0, w / 2 / np.tan(np.radians(35)), h / 2],
                      [0.0, 0.0, 1.0]])
    return {"images": images[None].to(device), "intrinsics": k.expand(1, 6, 3, 3).to(device),
            "cam_to_ego": torch.stack([_cam_to_ego(y) for y in CAM_YAWS])[None].to(device),
            "ego_to_global": ego_pose(2.5 * t)[None], "is_first": torch.tensor([t == 0]),
            "valid": torch.tensor([True]), "command": torch.tensor([2]),
            "ego_history": torch.tensor([[[-7.5, 0.0], [-5.0, 0.0], [-2.5, 0.0]]], device=device),
            "ego_history_mask": torch.tensor([[t >= 3, t >= 2, t >= 1]], device=device)}


def frames(cfg, n: int, corruption: str | None, seed: int = 0) -> list[torch.Tensor]:
    rng = np.random.default_rng(seed)
    h, w = cfg.data.image_hw
    out = []
    for t in range(n):
        rgb = street_frame(rng, cams=6, hw=(h, w))
        if corruption:
            rgb = corrupt(rgb, corruption, seed=t)
        out.append(normalise(rgb))
    return out


def sync(device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def timed(model, batch, state, device):
    sync(device)
    t0 = time.perf_counter()
    out, state = model(batch, state)
    sync(device)
    return time.perf_counter() - t0, out, state


def run(args) -> dict:
    device = torch.device(args.device)
    cfg_on = build_config(args.preset)
    cfg_off = build_config(args.preset, overrides={"rca.enabled": False})
    torch.manual_seed(0)
    on = build_model(cfg_on)
    if args.checkpoint:
        sd = torch.load(args.checkpoint, map_location="cpu", weights_only=True)
        on.load_state_dict(sd.get("model", sd))
    off = build_model(cfg_off)
    missing, unexpected = off.load_state_dict(on.state_dict(), strict=False)
    assert not missing and all(k.startswith("rca.") for k in unexpected)
    on, off = on.to(device).eval(), off.to(device).eval()
    result = {"preset": args.preset, "device": str(device), "threads": torch.get_num_threads(),
              "checkpoint": args.checkpoint or None, "frames": args.frames}
    with torch.no_grad():
        for cond in ("clean", args.corruption):
            imgs = frames(cfg_on, args.frames + args.warmup, None if cond == "clean" else cond)
            s_on, s_off = on.init_state(1), off.init_state(1)
            t_on, t_off, traces = [], [], []
            for t, img in enumerate(imgs):
                batch = make_batch(cfg_on, t, img, device)
                a, out, s_on = timed(on, batch, s_on, device)
                b, _, s_off = timed(off, batch, s_off, device)
                if t >= args.warmup:
                    t_on.append(a)
                    t_off.append(b)
                    traces.append(out["reliability"][0])
            routes = {}
            for tr in traces:
                routes[tr["route"]] = routes.get(tr["route"], 0) + 1
            result[cond] = {
                "ms_rca_on": 1e3 * statistics.median(t_on), "ms_rca_off": 1e3 * statistics.median(t_off),
                "ratio": statistics.median(t_on) / statistics.median(t_off),
                "mean_iters": float(np.mean([tr["iters"] for tr in traces])),
                "mean_R": float(np.mean([tr["R"] for tr in traces])),
                "mean_clarity": float(np.mean([tr["clarity"] for tr in traces])), "routes": routes}
    return result


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="tiny")
    p.add_argument("--frames", type=int, default=12)
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--checkpoint", default="")
    p.add_argument("--corruption", default="gaussian_noise", choices=CORRUPTIONS)
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--out", default="")
    args = p.parse_args()
    result = run(args)
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        atomic_write_text(Path(args.out), text + "\n")


if __name__ == "__main__":
    main()
