"""Runtime figures of Table X: parameters, GFLOPs, latency, FPS, peak memory, device.

Protocol (../shared/notes/metrics.md, "Table X"): batch size 1 (all six images are one frame); a few
warm-up calls first; then the mean wall time of `iters` calls of `step()`, with the device synchronised
before each clock read; FPS = 1000 / latency_ms. GFLOPs from `torch.utils.flop_counter.FlopCounterMode`
over one call (it counts a multiply-add as 2 FLOPs and covers the aten ops it knows: convolutions,
matmuls, attention; elementwise ops are not counted). Peak memory: on CUDA the
`torch.cuda.max_memory_allocated` over the timed calls (stats reset first); on CPU the process's peak
resident set size (Linux: VmHWM of /proc/self/status, else `resource.getrusage`; a lifetime
high-water mark of the process since it started its program, an upper bound, not the step alone). The
module knows nothing of the data: the caller's `step()` runs one frame through the model.
"""
from __future__ import annotations

import platform
import resource
import sys
import time
from dataclasses import dataclass
from typing import Callable

import torch


@dataclass
class RuntimeResult:
    device: str
    params_M: float
    GFLOPs: float | None
    latency_ms: float
    fps: float
    peak_memory_GB: float
    memory_kind: str            # "cuda_max_allocated" or "cpu_peak_rss"
    warmup: int
    iters: int
    precision: str = "fp32"     # fp32, or the autocast dtype measured (bf16 / fp16): `rctad bench --precision`

    def to_dict(self) -> dict:
        return dict(self.__dict__)


TRAINING_ONLY = ("perspective.",)  # modules that never run at inference (rctad/model/perspective_head.py)


def count_parameters(module: torch.nn.Module) -> int:
    """Parameters that inference uses (training-only auxiliary heads left out)."""
    return sum(p.numel() for n, p in module.named_parameters() if not n.startswith(TRAINING_ONLY))


def device_name(device: torch.device | str) -> str:
    device = torch.device(device)
    if device.type == "cuda":
        return f"cuda: {torch.cuda.get_device_name(device)}"
    return f"cpu: {platform.processor() or platform.machine()} ({torch.get_num_threads()} threads)"


def synchronize(device: torch.device | str) -> None:
    device = torch.device(device)
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def count_flops(step: Callable[[], object]) -> float | None:
    """FLOPs of one `step()` (None when the counter fails on an op it cannot trace).

    Grad mode stays on while counting: FlopCounterMode's module tracker asserts on a view of a
    parameter made under no_grad (it requires grad but has no grad_fn), as BEV queries are."""
    from torch.utils.flop_counter import FlopCounterMode
    try:
        with FlopCounterMode(display=False) as counter, torch.enable_grad():
            step()
    except (RuntimeError, NotImplementedError, TypeError):
        return None
    return float(counter.get_total_flops())


def time_steps(step: Callable[[], object], device: torch.device | str, warmup: int, iters: int) -> float:
    """Mean seconds per `step()` after `warmup` untimed calls, synchronising around every call."""
    with torch.no_grad():
        for _ in range(warmup):
            step()
        total = 0.0
        for _ in range(iters):
            synchronize(device)
            t0 = time.perf_counter()
            step()
            synchronize(device)
            total += time.perf_counter() - t0
    return total / max(iters, 1)


def cpu_peak_rss_gb() -> float:
    """This process's peak RSS. On Linux /proc/self/status VmHWM: getrusage's ru_maxrss keeps, across
    exec, the RSS of the image the process was forked from (a bench started by the demo reported the
    demo's 5.4 GB); VmHWM starts again with the exec'd program."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / (1024 ** 2)   # kB
    except OSError:
        pass
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux, bytes on macOS
    return kb / (1024 ** 3) if sys.platform == "darwin" else kb / (1024 ** 2)


def profile(step: Callable[[], object], module: torch.nn.Module, device: torch.device | str = "cpu",
            warmup: int = 3, iters: int = 10, flops: bool = True) -> RuntimeResult:
    """Measure `step()` (one frame through `module` on `device`), Table X's columns."""
    if iters < 1 or warmup < 0:
        raise ValueError("runtime profiling needs iters >= 1 and warmup >= 0")
    device = torch.device(device)
    gflops = None
    if flops:
        f = count_flops(step)
        gflops = None if f is None else f / 1e9
    if device.type == "cuda":
        synchronize(device)
        torch.cuda.reset_peak_memory_stats(device)
    seconds = time_steps(step, device, warmup, iters)
    if device.type == "cuda":
        peak, kind = torch.cuda.max_memory_allocated(device) / 1024 ** 3, "cuda_max_allocated"
    else:
        peak, kind = cpu_peak_rss_gb(), "cpu_peak_rss"
    return RuntimeResult(device_name(device), count_parameters(module) / 1e6, gflops, seconds * 1e3,
                         1.0 / seconds if seconds > 0 else float("inf"), peak, kind, warmup, iters)
