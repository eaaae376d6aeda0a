"""Memory of one training stream, measured: the numbers behind rctad/train/memory.py (docs/memory.md).

One stage-2 training step (forward, loss, backward, AdamW step) on one scene stream of the embedded
synthetic set, with the tensors autograd saves for backward counted by `torch.autograd.graph.
saved_tensors_hooks` (each storage once, parameters left out) and attributed to the module that saved
them: "image" (ResNet + FPN), "bev" (the BEV encoder's layers), "rest" (RCA, heads, planner, losses).
Also the peak resident set of the process (ru_maxrss) and the wall time of the step.

    nice python benchmarks/memory_per_stream.py --preset t [--set model.activation_checkpointing=true]
    nice python benchmarks/memory_per_stream.py --backbones      # saved bytes per input pixel, each depth

Runs on CPU; one stream (train.batch_size=1). Prints one JSON line.
"""
from __future__ import annotations

import argparse
import json
import resource
import time

import torch

GIB = float(1 << 30)


class SavedBytes:
    """saved_tensors_hooks that count each saved storage once, per the component running."""

    def __init__(self, params):
        self.param_ptrs = {p.untyped_storage().data_ptr() for p in params}
        self.seen: set[int] = set()
        self.by_part: dict[str, int] = {}
        self.part = ["rest"]

    def pack(self, t):
        if isinstance(t, torch.Tensor):
            ptr = t.untyped_storage().data_ptr()
            if ptr not in self.param_ptrs and ptr not in self.seen:
                self.seen.add(ptr)
                self.by_part[self.part[-1]] = self.by_part.get(self.part[-1], 0) + t.untyped_storage().nbytes()
        return t

    def tag(self, module, name: str) -> None:
        def enter(*_):
            self.part.append(name)

        def leave(*_):
            self.part.pop()
        module.register_forward_pre_hook(enter)
        module.register_forward_hook(leave)


def rss_gib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / GIB


def one_stream(preset: str, sets: list[str]) -> dict:
    from rctad.config import build_config, parse_sets
    from rctad.model import build_model
    from rctad.pipeline import build_train_stream, ensure_dataroot
    from rctad.train.optim import build_optimizer

    cfg = build_config(preset, overrides={**parse_sets(sets), "train.batch_size": 1, "train.global_batch": 0})
    torch.manual_seed(0)
    cfg, dataroot = ensure_dataroot(cfg)
    stream = build_train_stream(cfg, dataroot)
    model = build_model(cfg)
    model.set_stage(2)
    model.train()
    optimizer = build_optimizer(model, cfg.train, 2)
    params = sum(p.numel() for p in model.parameters())
    counter = SavedBytes(list(model.parameters()))
    counter.tag(model.encoder.backbone, "image")
    counter.tag(model.encoder.neck, "image")
    for layer in model.encoder.layers:
        counter.tag(layer, "bev")
    batch = next(stream)
    state = model.init_state(1)
    rss_before = rss_gib()
    t0 = time.monotonic()
    with torch.autograd.graph.saved_tensors_hooks(counter.pack, lambda t: t):
        out, state = model(batch, state)
        loss = model.loss(out, batch, 2)["total"]
    loss.backward()
    optimizer.step()
    wall = time.monotonic() - t0
    return {"preset": preset, "sets": sets, "params_m": round(params / 1e6, 2),
            "saved_gib": {k: round(v / GIB, 3) for k, v in counter.by_part.items()},
            "saved_total_gib": round(sum(counter.by_part.values()) / GIB, 3),
            "rss_before_step_gib": round(rss_before, 2), "peak_rss_gib": round(rss_gib(), 2),
            "step_s": round(wall, 1), "image_hw": list(cfg.data.image_hw), "bev_hw": list(cfg.data.bev_hw)}


def backbones(hw=(128, 352)) -> dict:
    """Saved bytes per input pixel of ResNet + FPN (training mode, fp32), per depth."""
    from rctad.model.backbone import ResNet
    from rctad.model.neck import FPN

    out = {}
    for depth in (18, 34, 50, 101):
        net = ResNet(depth, out_indices=(1, 2, 3))
        neck = FPN(net.out_channels, 256, num_outs=2)
        counter = SavedBytes(list(net.parameters()) + list(neck.parameters()))
        x = torch.randn(1, 3, *hw)
        with torch.autograd.graph.saved_tensors_hooks(counter.pack, lambda t: t):
            y = sum(f.sum() for f in neck(net(x)))
        y.backward()
        out[depth] = round(sum(counter.by_part.values()) / (hw[0] * hw[1]), 1)
    return {"bytes_per_pixel": out, "hw": list(hw)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="tiny")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--backbones", action="store_true")
    args = ap.parse_args()
    print(json.dumps(backbones() if args.backbones else one_stream(args.preset, args.set)))


if __name__ == "__main__":
    main()
