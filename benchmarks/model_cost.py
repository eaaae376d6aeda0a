"""Cost of the perception half (BEV encoder + Detection & Segmentation Head + map head), by hand:

    OMP_NUM_THREADS=2 python benchmarks/model_cost.py                 # t, l cost; tiny CPU speed
    python benchmarks/model_cost.py --presets t --no-tiny --gpu       # + t fwd/bwd under AMP on CUDA

Parameters and GFLOPs (torch.utils.flop_counter.FlopCounterMode, batch 1, six cameras = one frame) for
the t and l presets, beside the paper's Table X for the *whole* model (99.56 M parameters, 379 GFLOPs;
RCA and the planner are not counted here). FlopCounterMode counts 2 FLOPs per multiply-add and ignores
grid_sample, softmax and elementwise ops; GMACs = GFLOPs / 2 is printed too, since detection papers often
report multiply-adds as "FLOPs". Tiny preset: frames/s at batch 1 on CPU (eval forward) and the time of a
training step (forward + loss + backward) at batch 1 and 2.
"""
from __future__ import annotations

import argparse
import math
import time

import torch

from rctad.config import build_config
from rctad.model.perception import Perception
from rctad.model.params import model_params
from rctad.runtime.precision import autocast_dtype

PAPER = {"params_M": 99.56, "GFLOPs": 379.0}
CAM_YAWS = (0.0, -0.96, -1.92, math.pi, 1.92, 0.96)


def camera_rig(b: int, hw: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    """Six cameras at roughly the nuScenes yaws, 1.6 m up, focal length 0.7 * image width."""
    h, w = hw
    f = w * 0.7
    k = torch.tensor([[f, 0.0, w / 2], [0.0, f, h / 2], [0.0, 0.0, 1.0]]).expand(b, 6, 3, 3).clone()
    base = torch.tensor([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    t = torch.zeros(b, 6, 4, 4)
    t[..., 3, 3] = 1.0
    for i, yaw in enumerate(CAM_YAWS):
        c, s = math.cos(yaw), math.sin(yaw)
        t[:, i, :3, :3] = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ base
        t[:, i, :3, 3] = torch.tensor([1.0, 0.0, 1.6])
    return k, t


def make_batch(cfg, b: int, device) -> dict:
    h, w = cfg.data.image_hw
    hb, wb = cfg.data.bev_hw
    k, t = camera_rig(b, (h, w))
    g = torch.Generator().manual_seed(0)
    n = 12
    boxes = torch.cat([(torch.rand(n, 2, generator=g) - 0.5) * cfg.data.bev_range, torch.full((n, 1), 0.5),
                       torch.tensor([[1.9, 4.5, 1.6]]).expand(n, 3), torch.rand(n, 1, generator=g) * 6,
                       torch.randn(n, 2, generator=g)], 1)
    line = torch.stack([torch.linspace(-20, 20, cfg.data.map_points), torch.full((cfg.data.map_points,), 3.0)], -1)
    targets = [{"boxes": boxes.to(device), "labels": torch.randint(0, 10, (n,), generator=g).to(device),
                "vel_valid": torch.ones(n, dtype=torch.bool, device=device),
                "map_labels": torch.tensor([1, 2], device=device),
                "map_points": torch.stack([line, line.flip(0) - 6]).to(device)} for _ in range(b)]
    return {"images": torch.randn(b, 6, 3, h, w, generator=g).to(device), "intrinsics": k.to(device),
            "cam_to_ego": t.to(device), "seg": (torch.rand(b, 6, hb, wb, generator=g) > 0.8).float().to(device),
            "targets": targets, "valid": torch.ones(b, dtype=torch.bool, device=device)}


def parameter_table(model: Perception) -> dict[str, float]:
    parts = {"backbone": model.encoder.backbone, "neck": model.encoder.neck, "det_seg_head": model.det_seg,
             "map_head": model.map_head}
    table = {k: sum(p.numel() for p in m.parameters()) / 1e6 for k, m in parts.items()}
    encoder = sum(p.numel() for p in model.encoder.parameters()) / 1e6
    table["bev_encoder_rest"] = encoder - table["backbone"] - table["neck"]
    table["total"] = sum(p.numel() for p in model.parameters()) / 1e6
    return table


def count_gflops(model: Perception, batch: dict) -> dict[str, float]:
    from torch.utils.flop_counter import FlopCounterMode
    for p in model.parameters():     # FlopCounterMode's module tracker trips on views of grad leaves
        p.requires_grad_(False)
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        model(batch)
    per_module = counter.get_flop_counts()
    total = counter.get_total_flops() / 1e9
    backbone = sum(per_module.get("Perception.encoder.backbone", {}).values()) / 1e9
    return {"GFLOPs": total, "GMACs": total / 2, "backbone_GFLOPs": backbone}


def preset_cost(preset: str) -> None:
    torch.manual_seed(0)
    cfg = build_config(preset)
    model = Perception(model_params(cfg)).eval()
    params = parameter_table(model)
    t0 = time.perf_counter()
    flops = count_gflops(model, make_batch(cfg, 1, "cpu"))
    print(f"[{preset}] {cfg.model.backbone_depth=} image {cfg.data.image_hw} BEV {cfg.data.bev_hw} "
          f"embed {cfg.model.embed} (counted in {time.perf_counter() - t0:.0f} s)")
    print("  params (M): " + ", ".join(f"{k} {v:.2f}" for k, v in params.items()))
    print(f"  forward at batch 1: {flops['GFLOPs']:.1f} GFLOPs ({flops['GMACs']:.1f} GMACs), "
          f"backbone {flops['backbone_GFLOPs']:.1f} GFLOPs")
    print(f"  paper Table X, whole model: {PAPER['params_M']} M params, {PAPER['GFLOPs']:.0f} GFLOPs")


def timed(fn, warmup: int, iters: int, sync=lambda: None) -> float:
    for _ in range(warmup):
        fn()
    sync()
    t0 = time.perf_counter()
    for _ in range(iters):
        fn()
    sync()
    return (time.perf_counter() - t0) / iters


def tiny_speed(iters: int) -> None:
    torch.manual_seed(0)
    cfg = build_config("tiny")
    model = Perception(model_params(cfg))
    batch1 = make_batch(cfg, 1, "cpu")
    model.eval()
    with torch.no_grad():
        fwd = timed(lambda: model(batch1), 2, iters)
    print(f"[tiny] CPU threads {torch.get_num_threads()}: eval forward batch 1 {fwd * 1e3:.0f} ms "
          f"= {1 / fwd:.2f} frames/s; params {parameter_table(model)['total']:.2f} M")
    model.train()
    for b in (1, 2):
        batch = make_batch(cfg, b, "cpu")

        def train_step():
            model.zero_grad(set_to_none=True)
            out = model(batch)
            model.loss(out, batch)["total"].backward()
        step = timed(train_step, 1, iters)
        print(f"[tiny] train step (forward + loss + backward) batch {b}: {step * 1e3:.0f} ms")


def gpu_amp(preset: str, iters: int) -> None:
    if not torch.cuda.is_available():
        print("[gpu] no CUDA device: skipped")
        return
    dev = torch.device("cuda")
    torch.manual_seed(0)
    cfg = build_config(preset)
    model = Perception(model_params(cfg)).to(dev).train()
    batch = make_batch(cfg, 1, dev)
    dtype = autocast_dtype(dev)   # native bf16 only (V100 / T4 emulate it): fp16 there

    def step():
        model.zero_grad(set_to_none=True)
        with torch.autocast("cuda", dtype=dtype):
            out = model(batch)
            loss = model.loss(out, batch)["total"]
        loss.backward()
    torch.cuda.reset_peak_memory_stats()
    sec = timed(step, 3, iters, torch.cuda.synchronize)
    peak = torch.cuda.max_memory_allocated() / 2 ** 30
    model.eval()
    with torch.no_grad(), torch.autocast("cuda", dtype=dtype):
        fwd = timed(lambda: model(batch), 3, iters, torch.cuda.synchronize)
    print(f"[gpu {torch.cuda.get_device_name()}] {preset} AMP {dtype}: train step batch 1 {sec * 1e3:.0f} ms, "
          f"peak {peak:.2f} GiB; eval forward {fwd * 1e3:.0f} ms = {1 / fwd:.1f} frames/s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="t,l", help="comma list of presets to count (empty: none)")
    ap.add_argument("--no-tiny", action="store_true", help="skip the tiny CPU speed measurement")
    ap.add_argument("--gpu", action="store_true", help="also time the t preset under AMP on CUDA")
    ap.add_argument("--iters", type=int, default=5)
    args = ap.parse_args()
    for preset in filter(None, args.presets.split(",")):
        preset_cost(preset)
    if not args.no_tiny:
        tiny_speed(args.iters)
    if args.gpu:
        gpu_amp("t", args.iters)


if __name__ == "__main__":
    main()
