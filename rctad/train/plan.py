"""The plan of a training run: streams per rank, steps per stage, memory, decided before the first step.

Section IV-B trains with batch 8 for 50 epochs in two parts. Here:
- `train.global_batch` G > 0 is the batch over all ranks: each of the W ranks plays
  G / (W x train.accumulate) scene streams (1 per GPU on 8 GPUs for G = 8); G = 0 keeps
  `train.batch_size` streams per rank (the global batch then grows with the ranks).
- `train.stage{1,2}_epochs` E > 0 derives the stage's optimiser steps from the run's training split: the
  steps of E epochs of the scene streams (rctad/data/streams.py, the loader's own epochs: each step plays
  one key frame per stream, a slot that has run out of scenes is padded), divided by `train.accumulate`.
  Stage 1 plays epochs 0..E1-1 and stage 2 continues with the next E2. E = 0 keeps `train.stage{s}_steps`.
The plan is printed and written at the top of the run's config.toml; the derived values replace
`train.batch_size` and `train.stage{s}_steps` in the config the run uses.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

from rctad.data.streams import plan_epoch, scene_groups
from rctad.errors import UserError
from rctad.train.memory import GIB, MemoryEstimate


@dataclass(frozen=True)
class TrainPlan:
    world: int
    streams_per_rank: int
    accumulate: int
    frames: int                        # key frames in the training split
    epochs: dict[int, int]             # stage -> epochs (0: steps given directly)
    steps: dict[int, int]              # stage -> optimiser steps
    lr: float
    backbone_lr_mult: float
    weight_decay: float
    warmup_steps: int
    memory: MemoryEstimate | None = None
    free_bytes: float | None = None
    free_where: str = ""

    @property
    def global_batch(self) -> int:
        return self.streams_per_rank * self.world * self.accumulate

    def overrides(self) -> dict:
        """What the run's config takes from the plan."""
        out = {"train.batch_size": self.streams_per_rank}
        out.update({f"train.stage{s}_steps": n for s, n in self.steps.items()})
        return out

    def lines(self) -> list[str]:
        stages = ", ".join(f"stage {s}: {self.steps[s]} steps" + (f" ({e} epochs)" if (e := self.epochs[s]) else "")
                           for s in sorted(self.steps))
        out = [f"plan: {stages} over {self.frames} training frames",
               f"plan: AdamW lr {self.lr:g} (backbone x{self.backbone_lr_mult:g}), weight decay {self.weight_decay:g}, "
               f"cosine per stage after a linear warm-up of min({self.warmup_steps}, steps / 5) steps",
               f"plan: global batch {self.global_batch} = {self.streams_per_rank} stream(s) per rank x {self.world} rank(s)"
               f" x accumulate {self.accumulate}"]
        if self.memory is not None:
            free = "" if self.free_bytes is None else f"; {self.free_bytes / GIB:.1f} GiB free ({self.free_where})"
            out.append(f"plan: memory estimated at {self.memory.describe()}{free}")
        return out


def streams_per_rank(train_cfg, world: int) -> int:
    """G / (W x accumulate) for a global batch G, else `train.batch_size`; refuses a G that does not split."""
    g, acc = train_cfg.global_batch, max(1, train_cfg.accumulate)
    if g <= 0:
        return train_cfg.batch_size
    if g % (world * acc):
        raise UserError(f"train.global_batch {g} does not split over {world} rank(s) x train.accumulate {acc}; "
                        f"pick a global batch divisible by {world * acc} or another number of ranks")
    return g // (world * acc)


def epoch_steps(groups: list[list[int]], streams: int, world: int, seed: int, first: int, count: int) -> int:
    """Loader steps of epochs first .. first + count - 1 (the same on every rank)."""
    return sum(plan_epoch(groups, streams, e, seed=seed, world=world).steps for e in range(first, first + count))


def plan_training(cfg, records, world: int = 1) -> TrainPlan:
    """The plan of `cfg` over the training split `records` on `world` ranks (module docstring)."""
    t = cfg.train
    streams = streams_per_rank(t, world)
    groups = scene_groups(records)
    stages = [1, 2] if t.stage == 0 else [t.stage]
    epochs, steps, played = {}, {}, 0
    for s in stages:
        e = getattr(t, f"stage{s}_epochs")
        epochs[s] = e
        if e > 0:
            loader_steps = epoch_steps(groups, streams, world, t.seed, played, e)
            steps[s] = -(-loader_steps // max(1, t.accumulate))
            played += e
        else:
            steps[s] = getattr(t, f"stage{s}_steps")
    return TrainPlan(world=world, streams_per_rank=streams, accumulate=max(1, t.accumulate), frames=len(records),
                     epochs=epochs, steps=steps, lr=t.lr, backbone_lr_mult=t.backbone_lr_mult,
                     weight_decay=t.weight_decay, warmup_steps=t.warmup_steps)


def resolve_plan(cfg, records, world: int = 1):
    """(the config the run uses, its plan): `plan_training` with the derived values written into the config."""
    plan = plan_training(cfg, records, world)
    return cfg.with_overrides(plan.overrides()), plan


def with_memory(plan: TrainPlan, cfg, model, device) -> TrainPlan:
    """The plan with the memory estimate of this rank and what its device has free."""
    from rctad.train.memory import estimate, free_bytes

    parameters = sum(p.numel() for p in model.parameters())
    free, where = free_bytes(device)
    return replace(plan, memory=estimate(cfg, plan.streams_per_rank, parameters, device.type),
                   free_bytes=free, free_where=where)


def enforce_memory(plan: TrainPlan, cfg) -> None:
    """Refuses (UserError, one line) a run whose estimate exceeds what is free, unless `train.memory_check`
    is off."""
    from rctad.train.memory import check_fits

    if cfg.train.memory_check and plan.memory is not None:
        check_fits(plan.memory, plan.free_bytes, plan.free_where)


def check_budgets(max_steps: int | None, time_budget_s: float | None) -> None:
    """`--max-steps` (a count of optimiser steps, >= 0; 0 leaves a stage without steps, which
    `planned_steps` names) and `--time-budget` (a finite number of seconds > 0); None: no cap."""
    import math
    if max_steps is not None and (isinstance(max_steps, bool) or max_steps < 0):
        raise UserError(f"--max-steps must be a non-negative number of optimiser steps per stage, got {max_steps}")
    if time_budget_s is not None and not (math.isfinite(time_budget_s) and time_budget_s > 0):
        raise UserError(f"--time-budget must be a positive number of seconds, got {time_budget_s}; leave it out "
                        f"for no budget")


def planned_steps(cfg, stage: int, max_steps: int | None) -> int:
    """The steps stage `stage` runs: the plan's, capped by `max_steps` (`--max-steps`); refuses zero steps."""
    steps = cfg.train.stage1_steps if stage == 1 else cfg.train.stage2_steps
    if max_steps is not None:
        steps = min(steps, max_steps) if steps > 0 else max_steps
    if steps <= 0:
        raise UserError(f"stage {stage} has no steps: set train.stage{stage}_steps (or train.stage{stage}_epochs) or pass --max-steps")
    return steps


def toml_header(plan: TrainPlan) -> str:
    """The plan as TOML comments, for the top of the run's config.toml."""
    return "".join(f"# {line}\n" for line in plan.lines())
