"""torch.distributed set-up under torchrun: NCCL on GPUs, gloo on CPU. One process per rank;
rank 0 alone writes checkpoints, logs and progress. Without torchrun everything is world size 1.

Rules for collectives (docs/gpu.md):
- every tensor handed to `all_reduce_mean` / `all_reduce_max` lives on the run's device (an NCCL group
  has no CPU backend); they refuse anything else with a clear error, on gloo too, so CPU tests catch it;
- Python objects (predictions, metrics, per-rank stream state) travel through `object_group()`, a gloo
  group with a long timeout (`OBJECT_TIMEOUT`): the ranks waiting there while rank 0 scores with the
  devkit for many minutes must not trip NCCL's 10-minute watchdog.
"""
from __future__ import annotations

import contextlib
import datetime
import os
from dataclasses import dataclass

import torch
import torch.distributed as dist

from rctad.errors import UserError

OBJECT_TIMEOUT = datetime.timedelta(hours=4)  # how long ranks wait for rank 0's scoring / writing
_OBJECT_GROUP: list = []                       # [group] once created (one per process group)
_SESSION_DEPTH = [0]


@dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    world: int = 1
    local_rank: int = 0
    device: torch.device = torch.device("cpu")

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def _single_device(device: str) -> torch.device:
    """--device for one process: auto (cuda:0 where a GPU is visible), cpu, cuda or cuda:N (that GPU)."""
    if device == "auto":
        return torch.device("cuda", 0) if torch.cuda.is_available() else torch.device("cpu")
    try:
        dev = torch.device(device)
    except RuntimeError:
        raise UserError(f"--device '{device}' is not a device; pass auto, cpu, cuda or cuda:N") from None
    if dev.type == "cpu":
        return dev
    if dev.type != "cuda":
        raise UserError(f"--device '{device}': only cpu and cuda are supported; pass auto, cpu, cuda or cuda:N")
    count = torch.cuda.device_count() if torch.cuda.is_available() else 0
    index = 0 if dev.index is None else dev.index
    if index >= count:
        raise UserError(f"--device '{device}': {count} CUDA device(s) visible; pass cpu or cuda:0..{max(count - 1, 0)}")
    torch.cuda.set_device(index)   # kernels and allocations without an explicit device go there too
    return torch.device("cuda", index)


def launched_as_main() -> bool:
    """False in a process torchrun started as a rank other than 0 (RANK in the environment), known
    before the process group exists. Such a rank writes nothing, so it leaves the checks of the output
    folder to rank 0: it would see rank 0's own lock there as another writer's."""
    return int(os.environ.get("RANK", "0")) == 0


def init_distributed(device: str = "auto") -> DistInfo:
    """Join the process group torchrun describes in the environment, or run alone. Alone, `device` is
    honoured as given (cuda:1 is GPU 1); under torchrun rank r uses cuda:LOCAL_RANK."""
    if "RANK" not in os.environ or int(os.environ.get("WORLD_SIZE", "1")) == 1:
        return DistInfo(device=_single_device(device))
    want_cuda = torch.cuda.is_available() if device == "auto" else device.startswith("cuda")
    if want_cuda and ":" in device:
        raise UserError(f"--device '{device}' under torchrun: each rank uses cuda:LOCAL_RANK; pass --device cuda "
                        f"and choose the GPUs with CUDA_VISIBLE_DEVICES")
    rank, world = int(os.environ["RANK"]), int(os.environ["WORLD_SIZE"])
    local = int(os.environ.get("LOCAL_RANK", "0"))
    if want_cuda:
        torch.cuda.set_device(local)
        dev = torch.device("cuda", local)
    else:
        dev = torch.device("cpu")
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if want_cuda else "gloo")
    return DistInfo(rank=rank, world=world, local_rank=local, device=dev)


@contextlib.contextmanager
def session(device: str = "auto"):
    """`init_distributed` for a whole command (evaluation, a grid, an ablation); nested sessions share
    the outer one, and the outermost destroys the process group on the way out."""
    info = init_distributed(device)
    _SESSION_DEPTH[0] += 1
    try:
        yield info
    finally:
        _SESSION_DEPTH[0] -= 1
        if _SESSION_DEPTH[0] == 0:
            shutdown(info)


def check_device(value: torch.Tensor, info: DistInfo) -> torch.Tensor:
    """Refuse a tensor that is not on the run's device before it reaches a collective (NCCL would fail
    on a CPU tensor on the first step of every multi-GPU run; gloo would not notice)."""
    if value.device != info.device:
        raise RuntimeError(f"collective on a tensor on {value.device}, but this run's device is {info.device}; "
                           f"create it on info.device")
    return value


def all_reduce_mean(value: torch.Tensor, info: DistInfo) -> torch.Tensor:
    if info.world > 1:
        value = check_device(value, info).clone()
        dist.all_reduce(value, op=dist.ReduceOp.SUM)
        value /= info.world
    return value


def all_reduce_sum(value: torch.Tensor, info: DistInfo) -> torch.Tensor:
    if info.world > 1:
        value = check_device(value, info).clone()
        dist.all_reduce(value, op=dist.ReduceOp.SUM)
    return value


def any_rank(flag: bool, info: DistInfo) -> bool:
    """True on every rank when `flag` is True on at least one (one decision for all ranks)."""
    if info.world == 1:
        return bool(flag)
    value = torch.tensor([1.0 if flag else 0.0], device=info.device)
    dist.all_reduce(check_device(value, info), op=dist.ReduceOp.MAX)
    return bool(value.item() > 0)


def object_group():
    """A gloo group over all ranks for object collectives, with the long OBJECT_TIMEOUT (created once,
    by every rank at the same call)."""
    if not _OBJECT_GROUP or _OBJECT_GROUP[0][0] is not dist.group.WORLD:
        _OBJECT_GROUP[:] = [(dist.group.WORLD, dist.new_group(backend="gloo", timeout=OBJECT_TIMEOUT))]
    return _OBJECT_GROUP[0][1]


def gather_to_main(obj, info: DistInfo) -> list | None:
    """Every rank's `obj`, in rank order, on rank 0 (None elsewhere); through the object group."""
    if info.world == 1:
        return [obj]
    parts = [None] * info.world if info.is_main else None
    dist.gather_object(obj, parts, dst=0, group=object_group())
    return parts


def share_from_main(obj, info: DistInfo):
    """Rank 0's `obj` on every rank (the others pass anything); through the object group, so the ranks
    may wait for rank 0 as long as OBJECT_TIMEOUT."""
    if info.world == 1:
        return obj
    box = [obj if info.is_main else None]
    dist.broadcast_object_list(box, src=0, group=object_group())
    return box[0]


def barrier(info: DistInfo) -> None:
    if info.world > 1:
        dist.barrier()


def shutdown(info: DistInfo) -> None:
    if info.world > 1 and dist.is_initialized():
        _OBJECT_GROUP.clear()
        dist.destroy_process_group()


def to_device(batch: dict, device: torch.device) -> dict:
    """A batch (tensors, nested dicts and lists of them) on `device`; unchanged on the CPU."""
    def move(x):
        if torch.is_tensor(x):
            return x.to(device, non_blocking=True)
        if isinstance(x, dict):
            return {k: move(v) for k, v in x.items()}
        if isinstance(x, list):
            return [move(v) for v in x]
        return x
    return move(batch) if device.type != "cpu" else batch
