"""`SceneStreamLoader`: batches of B parallel scene streams, in order, resumable, DDP-sharded.

Worker design: the B slots are dealt to the workers (slot s to worker s mod n, n <= B), and each
worker plays its slots step by step through an IterableDataset, so the frames of one stream are
always made by one process in order; that is what lets the corruption hook see the stream's
previous frame. Each worker yields (step, {slot: item}) parts; the main process merges the parts
of a step into one batch (by step number, so it does not rely on the DataLoader's round-robin), and
a worker's UserError comes back as the same one-line UserError. With `num_workers=0` the same
iterable runs in-process.

Position: `epoch` and `step` (batches already delivered in that epoch). `next(loader)` runs
forever (epoch after epoch, as the training loop wants); `one_epoch()` yields the rest of the
current epoch (evaluation). `state_dict()` / `load_state_dict()` resume at the exact next batch.
"""
from __future__ import annotations

import logging
from pathlib import Path

import torch
from torch.utils.data import DataLoader, IterableDataset, get_worker_info

from rctad.data.corrupt import CorruptFn
from rctad.data.frames import FrameDataset, collate
from rctad.data.records import SampleRecord
from rctad.data.streams import PAD, StreamPlan, plan_epoch, scene_groups
from rctad.errors import UserError

log = logging.getLogger(__name__)


def _identity(x):
    return x


class _StreamParts(IterableDataset):
    """Plays the slots of this worker from `start` to the end of the epoch's plan."""

    def __init__(self, frames: FrameDataset, plan: StreamPlan, start: int):
        self.frames, self.plan, self.start = frames, plan, start

    def __iter__(self):
        info = get_worker_info()
        wid, nw = (0, 1) if info is None else (info.id, info.num_workers)
        slots = [s for s in range(len(self.plan.slots)) if s % nw == wid]
        previous: dict[int, tuple[int, list] | None] = {s: None for s in slots}
        try:
            for step in range(self.start, self.plan.steps):
                part = {}
                for s in slots:
                    idx = self.plan.at(s, step)
                    if idx == PAD:
                        part[s], previous[s] = self.frames.padding(), None
                        continue
                    prev = previous[s]
                    prev_imgs = prev[1] if prev is not None and prev[0] == idx - 1 and \
                        self.frames.records[idx].index_in_scene > 0 else None
                    part[s], imgs = self.frames.frame(idx, prev_imgs)
                    previous[s] = (idx, imgs)
                yield step, part
        except UserError as err:
            yield "error", str(err)


class SceneStreamLoader:
    """B scene streams over `records` (module docstring). `image_hw` is the network input (H, W)."""

    def __init__(self, records: list[SampleRecord], dataroot: str | Path, image_hw: tuple[int, int],
                 batch_size: int, *, shuffle: bool = True, seed: int = 0, rank: int = 0, world: int = 1,
                 num_workers: int = 0, corrupt: CorruptFn | None = None, decode_threads: int | None = None):
        if batch_size < 1:
            raise UserError(f"batch size must be at least 1, got {batch_size}")
        if not 0 <= rank < world:
            raise UserError(f"rank {rank} is outside a world of {world}")
        if not records:
            raise UserError("no records to stream; check the split")
        threads = decode_threads if decode_threads is not None else (6 if num_workers == 0 else 1)
        self.frames = FrameDataset(records, dataroot, image_hw, corrupt=corrupt, decode_threads=threads)
        self.groups = scene_groups(records)
        self.batch_size, self.shuffle, self.seed = batch_size, shuffle, seed
        self.rank, self.world = rank, world
        self.num_workers = min(num_workers, batch_size)
        self.epoch, self.step = 0, 0
        self._it = None

    # position -------------------------------------------------------------------------------
    def plan(self, epoch: int | None = None) -> StreamPlan:
        return plan_epoch(self.groups, self.batch_size, self.epoch if epoch is None else epoch, seed=self.seed,
                          shuffle=self.shuffle, rank=self.rank, world=self.world)

    def __len__(self) -> int:
        """Steps (batches) per epoch."""
        return self.plan().steps

    def state_dict(self) -> dict:
        return {"epoch": self.epoch, "step": self.step, "seed": self.seed, "batch_size": self.batch_size,
                "world": self.world, "rank": self.rank, "num_scenes": len(self.groups)}

    def load_state_dict(self, state: dict) -> None:
        current = self.state_dict()
        for k in ("seed", "batch_size", "world", "num_scenes"):
            if state.get(k, current[k]) != current[k]:
                log.warning("resuming a stream saved with %s=%s (now %s): the order will differ", k, state[k], current[k])
        self._close()
        self.epoch, self.step = int(state["epoch"]), int(state["step"])

    # iteration ------------------------------------------------------------------------------
    def _batches(self):
        """Batches of the current epoch from the current step; advances `step`, then `epoch`."""
        plan = self.plan()
        parts = _StreamParts(self.frames, plan, self.step)
        if self.num_workers > 0:
            source = DataLoader(parts, batch_size=None, num_workers=self.num_workers, collate_fn=_identity)
        else:
            source = parts
        pending: dict[int, dict] = {}
        for step, part in source:
            if step == "error":
                raise UserError(part)
            pending.setdefault(step, {}).update(part)
            while self.step in pending and len(pending[self.step]) == self.batch_size:
                slots = pending.pop(self.step)
                self.step += 1
                yield collate([slots[s] for s in range(self.batch_size)])
        self.epoch, self.step = self.epoch + 1, 0

    def one_epoch(self):
        """The remaining batches of the current epoch."""
        self._close()
        yield from self._batches()

    def __iter__(self):
        return self

    def __next__(self) -> dict:
        for _ in range(2):  # the second try starts the next epoch
            if self._it is None:
                self._it = self._batches()
            try:
                return next(self._it)
            except StopIteration:
                self._it = None
        raise UserError("the stream has no frames on this rank; use fewer ranks than scenes")

    def _close(self) -> None:
        if self._it is not None:
            self._it.close()
            self._it = None
