"""The training loop of RCT-AD, top to bottom (Section IV-B: two stages, AdamW, cosine).

Stage 1 trains perception (backbone, BEV encoder, Detection and Segmentation Head, map head) and
L_mem, with RCA routing every frame as reliable; stage 2 trains end to end from the stage-1 weights
(adds motion and planning, RCA routes by tau; `train.stage2_perception_lr_mult` may slow perception
down there). Frames arrive in scene order as B parallel streams per rank; the model's temporal state (RCA memory,
tracker, planner LSTM) is carried between steps, detached, and reset at scene starts.

Files in the run directory (rank 0 only): `config.toml`, `metrics.jsonl` (one line per logged
step), `last.pt` (the resume point), `stage1.pt`, `final.pt`, `summary.json`, and with
`train.snapshot_every` weights-only `snapshots/stage{s}_step{N}.pt`.
"""
from __future__ import annotations

import contextlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch.nn.parallel import DistributedDataParallel

from rctad.config import Config, to_toml
from rctad.errors import UserError
from rctad.runtime import checkpoint as ckpt_io
from rctad.runtime.model_io import weights_record
from rctad.runtime.distributed import (DistInfo, all_reduce_mean, any_rank, barrier, gather_to_main,
                                      launched_as_main, session, to_device)
from rctad.runtime.precision import autocast_dtype
from rctad.train.optim import build_optimizer, build_scheduler, freeze_for_stage, frozen_in_stage
from rctad.train.plan import check_budgets, enforce_memory, planned_steps, resolve_plan, toml_header, with_memory
from rctad.train.progress import TrainProgress
from rctad.train.settle import pass_lines, settle_statistics, with_fitted_alphas
from rctad.model.state import move_state
from rctad.train.state_io import from_plain, plain_to, to_plain
from rctad.utils.io import atomic_write_text
from rctad.utils.rundir import check_train_target, clear_run, exclusive_writer


class NonFiniteLoss(UserError):
    """The loss became NaN/inf; the run stops and the last good checkpoint stays in place."""


@dataclass
class StageStatus:
    stage: int
    step: int = 0          # optimiser steps done in this stage
    total: int = 0         # planned optimiser steps
    stopped_by: str = ""   # "", "max_steps", "time_budget"


@dataclass
class TrainResult:
    run_dir: Path
    stages: list[StageStatus] = field(default_factory=list)
    final_checkpoint: Path | None = None
    wall_s: float = 0.0
    last_losses: dict[str, float] = field(default_factory=dict)
    cue_reference: dict | None = None   # RCA cue calibration (reference and floor) after the last stage


def train(cfg: Config, run_dir: str | Path, *, resume: bool = False, overwrite: bool = False,
          max_steps: int | None = None, time_budget_s: float | None = None, device: str = "auto",
          show_progress: bool = True, fail_at_step: int | None = None) -> TrainResult:
    """Run both stages (or `cfg.train.stage`) and return where the weights are.

    `max_steps` caps the optimiser steps of each stage; `time_budget_s` caps the wall time of the
    whole call (split over the stages in proportion to their planned steps). `fail_at_step` injects a
    NaN loss at that global step (for the test of the non-finite guard). An existing run in `run_dir`
    is continued (`resume`), replaced (`overwrite`) or refused; one writer at a time (rctad.utils.rundir).
    """
    run_dir = Path(run_dir)
    check_budgets(max_steps, time_budget_s)
    check_train_target(run_dir, resume, overwrite, writer=launched_as_main())   # rank 0 writes (and locks) it
    start = _resume_point(run_dir, cfg, resume)  # refuse a wrong checkpoint before any data work
    with session(device) as info:   # nested in an ablation's session: that one destroys the group
        with exclusive_writer(run_dir) if info.is_main else contextlib.nullcontext():
            return _train(cfg, run_dir, start, info, max_steps, time_budget_s, show_progress, fail_at_step,
                          overwrite)


def _train(cfg: Config, run_dir: Path, start: dict | None, info: DistInfo, max_steps: int | None,
           time_budget_s: float | None, show_progress: bool, fail_at_step: int | None,
           overwrite: bool = False) -> TrainResult:
    from rctad.pipeline import build_train_stream, ensure_dataroot, split_records  # lazy: devkit import is slow
    from rctad.model import build_model

    stages = [1, 2] if cfg.train.stage == 0 else [cfg.train.stage]
    cfg, dataroot = ensure_dataroot(cfg, announce=info.is_main)
    records = split_records(cfg, dataroot, cfg.data.train_split)
    cfg, plan = resolve_plan(cfg, records, info.world)      # streams per rank, steps per stage (plan.py)
    planned = {s: planned_steps(cfg, s, max_steps) for s in stages}   # refused here: nothing written yet
    torch.manual_seed(cfg.train.seed)
    stream = build_train_stream(cfg, dataroot, rank=info.rank, world=info.world, records=records)
    model = build_model(cfg)
    plan = with_memory(plan, cfg, model, info.device)
    if info.is_main and show_progress:
        print("\n".join(plan.lines() + pass_lines(cfg, planned)), flush=True)
    enforce_memory(plan, cfg)                                # refused here when the run cannot fit
    model = model.to(info.device)
    if cfg.train.init_from and start is None:   # a resume point wins: it already holds these weights
        init_weights(model, cfg)
    cfg = carry_fitted_alphas(model, cfg, start)
    # ImageNet weights (cfg.model.pretrained, a local torchvision file) load inside the encoder.
    result = TrainResult(run_dir=run_dir)
    if info.is_main:
        if overwrite:
            clear_run(run_dir)   # every check has passed: the old run goes as a whole
        run_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(run_dir / "config.toml", toml_header(plan) + to_toml(cfg))
    budget = time_budget_s if time_budget_s is not None else (cfg.train.time_budget_s or None)
    t0 = time.monotonic()
    for s in stages:
        if start and s < start["stage"]:
            result.stages.append(StageStatus(stage=s, step=planned[s], total=planned[s]))
            continue
        remaining = None if budget is None else budget - (time.monotonic() - t0)
        share = None if remaining is None else remaining * planned[s] / max(1, sum(planned[x] for x in stages if x >= s))
        span = (sum(planned[x] for x in stages if x < s), sum(planned.values())) if cfg.train.one_cosine else None
        status = _run_stage(model, stream, cfg, s, planned[s], run_dir, info, result,
                            start if start and start["stage"] == s else None,
                            share, show_progress, fail_at_step, span)
        result.stages.append(status)
        start = None
        result.cue_reference = settle_statistics(model, cfg, dataroot, steps=planned[s], rank=info.rank, world=info.world)
        cfg = with_fitted_alphas(cfg, result.cue_reference)        # final.pt / stage1.pt record the fitted weights
        if info.is_main and s == 1 and len(stages) > 1:
            _save(run_dir / "stage1.pt", model, None, None, None, stream, cfg, status)
    if info.is_main:
        result.final_checkpoint = _save(run_dir / "final.pt", model, None, None, None, stream, cfg, result.stages[-1])
    result.wall_s = time.monotonic() - t0
    if info.is_main:
        _write_summary(result)
    barrier(info)
    return result


def _run_stage(model, stream, cfg: Config, stage: int, total: int, run_dir: Path, info: DistInfo,
               result: TrainResult, start: dict | None, budget_s: float | None, show_progress: bool,
               fail_at_step: int | None, span: tuple[int, int] | None = None) -> StageStatus:
    """One stage: optimiser, schedule (`span`: its offset into one cosine over the run), the step loop,
    periodic checkpoints."""
    model.set_stage(stage)  # stage 1: RCA routes every frame as reliable; the loss leaves the planner out
    freeze_for_stage(model, cfg.train, stage)   # before DDP: it registers only trainable parameters
    ddp = _wrap(model, info)
    optimizer = build_optimizer(model, cfg.train, stage)
    offset, whole = span or (0, None)
    scheduler = build_scheduler(optimizer, total, cfg.train.warmup_steps, cfg.train.lr_floor, offset, whole)
    use_amp, amp_dtype = _amp_settings(cfg, info.device)
    scaler = torch.amp.GradScaler("cuda", enabled=use_amp and amp_dtype == torch.float16)
    status = StageStatus(stage=stage, total=total)
    state = model.init_state(cfg.train.batch_size)
    if start is not None:
        own = rank_entry(start, info)
        _restore(start, own, model, optimizer, scheduler, scaler, stream)
        status.step = start["step"]
        if own.get("stream_state") is not None:   # loaded onto the CPU: back where a fresh run keeps it
            state = move_state(from_plain(own["stream_state"]), info.device)
    progress = TrainProgress(stage, total, enabled=show_progress and info.is_main, log_path=run_dir / "metrics.jsonl" if info.is_main else None)
    t0 = time.monotonic()
    set_train_mode(model, cfg, stage)
    with progress, _frozen_encoder_cache(model, cfg, stage):
        progress.advance_to(status.step)
        while status.step < total:
            if budget_s is not None and any_rank(time.monotonic() - t0 > budget_s, info):
                status.stopped_by = "time_budget"   # one decision for all ranks: none may stop alone
                break
            losses, state = _optimiser_step(ddp, model, stream, state, optimizer, scheduler, scaler,
                                            cfg, info, use_amp, amp_dtype, status, fail_at_step, run_dir)
            status.step += 1
            result.last_losses = losses
            progress.update(status.step, losses, scheduler.get_last_lr()[0])
            if status.step % cfg.train.ckpt_every == 0 or status.step == total:
                _save_last(run_dir, model, optimizer, scheduler, scaler, stream, cfg, status, state, info)
            if info.is_main and cfg.train.snapshot_every > 0 and status.step % cfg.train.snapshot_every == 0:
                _save(snapshot_path(run_dir, stage, status.step), model, None, None, None, stream, cfg, status)
    if status.stopped_by:
        _save_last(run_dir, model, optimizer, scheduler, scaler, stream, cfg, status, state, info)
    return status


def _optimiser_step(ddp, model, stream, state, optimizer, scheduler, scaler, cfg: Config, info: DistInfo,
                    use_amp: bool, amp_dtype, status: StageStatus, fail_at_step: int | None, run_dir: Path):
    """`accumulate` consecutive frames, one optimiser update. Returns mean losses and the new state."""
    optimizer.zero_grad(set_to_none=True)
    sums: dict[str, float] = {}
    for micro in range(cfg.train.accumulate):
        batch = to_device(next(stream), info.device)
        sync = micro == cfg.train.accumulate - 1
        ctx = ddp.no_sync() if (not sync and isinstance(ddp, DistributedDataParallel)) else contextlib.nullcontext()
        with ctx:
            with torch.autocast(info.device.type, dtype=amp_dtype, enabled=use_amp):
                out, state = ddp(batch, state)
                losses = model.loss(out, batch, status.stage)
            total = losses["total"] / cfg.train.accumulate
            global_step = status.step + 1
            if fail_at_step is not None and global_step >= fail_at_step:
                total = total * float("nan")
            _check_finite(total, losses, status, info, run_dir)
            scaler.scale(total).backward()
        values = torch.stack([v.detach().float().reshape(()).to(info.device)            # one host sync per step,
                              for v in losses.values()]).tolist()                          # not one per loss term
        for k, v in zip(losses, values):
            sums[k] = sums.get(k, 0.0) + v / cfg.train.accumulate
    sums = _mean_over_ranks(sums, info)
    scaler.unscale_(optimizer)
    if cfg.train.grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.train.grad_clip)
    scaler.step(optimizer)
    scaler.update()
    scheduler.step()
    return sums, state


def _mean_over_ranks(values: dict[str, float], info: DistInfo) -> dict[str, float]:
    """The logged loss terms as their mean over ranks: each rank's loss is its share of the global-batch
    loss times the world size (rctad/model/loss_norm.py), so the mean equals the one-process value."""
    if info.world == 1:
        return values
    keys = list(values)
    vals = all_reduce_mean(torch.tensor([values[k] for k in keys], dtype=torch.float64, device=info.device), info)
    return dict(zip(keys, vals.tolist()))


def finite_flag(total: torch.Tensor, info: DistInfo) -> torch.Tensor:
    """(1,) 1.0 where this rank's loss is finite, on the run's device (what the all-reduce is handed)."""
    return torch.isfinite(total.detach()).float().reshape(1).to(info.device)


def _check_finite(total: torch.Tensor, losses: dict, status: StageStatus, info: DistInfo, run_dir: Path) -> None:
    ok = all_reduce_mean(finite_flag(total, info), info)
    if float(ok) < 1.0:
        bad = [k for k, v in losses.items() if not math.isfinite(float(v.detach()))] or ["total"]
        kept = run_dir / "last.pt"
        where = f"last good checkpoint kept: {kept}" if kept.exists() else "no checkpoint was written yet"
        raise NonFiniteLoss(f"loss became non-finite at stage {status.stage} step {status.step + 1} "
                            f"(terms: {', '.join(bad)}); {where}; lower train.lr or check the data")


@contextlib.contextmanager
def _frozen_encoder_cache(model, cfg: Config, stage: int):
    """A stage that does not train the encoder computes its output once per training frame: later epochs
    look it up (rctad/runtime/encoder_cache.py; the same values, as in evaluation). The cache is LRU and
    bounded by `train.frozen_encoder_cache_gib`: a split whose outputs do not fit gains nothing (every
    epoch evicts what the next one needs), so size it to the split or turn it off (0)."""
    if "encoder" not in frozen_in_stage(cfg.train, stage) or cfg.train.frozen_encoder_cache_gib <= 0:
        yield
        return
    from rctad.runtime.encoder_cache import EncoderCache
    model.encoder_cache = EncoderCache(max_bytes=int(cfg.train.frozen_encoder_cache_gib * (1 << 30)))
    try:
        yield
    finally:
        model.encoder_cache = None


def set_train_mode(model, cfg: Config, stage: int) -> None:
    """train() everywhere, except BatchNorm layers under `model.norm_eval` (frozen statistics) and the
    modules this stage freezes (`train.optim.frozen_in_stage`: eval mode, so their statistics stay)."""
    model.train()
    for name in frozen_in_stage(cfg.train, stage):
        module = getattr(model, name, None)
        if module is not None:
            module.eval()
    if cfg.model.norm_eval:
        for m in model.modules():
            if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
                m.eval()


def _wrap(model, info: DistInfo):
    """DDP over the ranks. On GPUs BatchNorm is synchronised across ranks (SyncBatchNorm) so the
    statistics are those of the global batch; gloo on CPU cannot sync them, so there each rank's
    BatchNorm sees its own streams unless `model.norm_eval` freezes them."""
    if info.world == 1:
        return model
    if info.device.type == "cuda":
        model = torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
        return DistributedDataParallel(model, device_ids=[info.device.index], find_unused_parameters=True)
    return DistributedDataParallel(model, find_unused_parameters=True)


def _amp_settings(cfg: Config, device: torch.device):
    """(autocast on?, dtype): bf16 (fp16 where unsupported) on CUDA under train.amp; bf16 on CPU
    under train.amp_cpu."""
    if device.type == "cpu" and cfg.train.amp_cpu:
        return True, torch.bfloat16
    if not (cfg.train.amp and device.type == "cuda"):
        return False, torch.float32
    return True, autocast_dtype(device)


def init_weights(model, cfg: Config) -> None:
    """Load `train.init_from` (an rctad checkpoint of the same model, e.g. a stage1.pt, or a run of the
    preset this one continues: tiny-synth-planner from tiny-synth) into the model; the shapes and
    parameter names decide whether it fits, not the preset's name."""
    ckpt = ckpt_io.load_checkpoint(cfg.train.init_from)
    try:
        missing, unexpected = model.load_state_dict(ckpt["model"], strict=False)
    except RuntimeError as err:                  # shapes differ: another embed width, grid, ...
        raise UserError(f"train.init_from '{cfg.train.init_from}' does not fit this model "
                        f"({str(err).splitlines()[-1].strip()[:120]}); pass a checkpoint of the same model size") from None
    if missing or unexpected:
        what = f"missing {missing[:3]}" if missing else f"unexpected {unexpected[:3]}"
        raise UserError(f"train.init_from '{cfg.train.init_from}' does not fit this model ({what}); "
                        f"pass a checkpoint trained with the same model switches")


def carry_fitted_alphas(model, cfg: Config, start: dict | None) -> Config:
    """With `train.fit_alphas`, a run that continues weights (a resume point, else `train.init_from`) scores
    Eq. 2 with the weights fitted after their last stage, as the run that wrote them did."""
    if not cfg.train.fit_alphas or getattr(model, "rca", None) is None:
        return cfg
    source = start if start is not None else (ckpt_io.load_checkpoint(cfg.train.init_from) if cfg.train.init_from else None)
    alphas = ((source or {}).get("config") or {}).get("rca", {}).get("alphas")
    if alphas is None:
        return cfg
    model.rca.use_alphas(tuple(alphas))
    return cfg.with_overrides({"rca.alphas": tuple(alphas)})


def snapshot_path(run_dir: Path, stage: int, step: int) -> Path:
    """Where `train.snapshot_every` keeps the weights of a step (for learning curves)."""
    return Path(run_dir) / "snapshots" / f"stage{stage}_step{step:06d}.pt"


def _save(path: Path, model, optimizer, scheduler, scaler, stream, cfg: Config, status: StageStatus, state=None,
          ranks: list | None = None) -> Path:
    payload = weights_record(model.state_dict(), cfg.to_dict(), status.stage, status.step, total=status.total,
                             sampler=stream.state_dict(), rng=ckpt_io.rng_state())
    if optimizer is not None:
        payload.update(optimizer=optimizer.state_dict(), scheduler=scheduler.state_dict(), scaler=scaler.state_dict())
    if state is not None:
        payload["stream_state"] = to_plain(state)
    if ranks is not None:
        payload["ranks"] = ranks
    return ckpt_io.atomic_save(payload, path)


def _rank_part(stream, state) -> dict:
    """What differs between ranks: the stream position, the RNG and the temporal state (on the CPU)."""
    return {"sampler": stream.state_dict(), "rng": ckpt_io.rng_state(),
            "stream_state": plain_to(to_plain(state), "cpu") if state is not None else None}


def _save_last(run_dir: Path, model, optimizer, scheduler, scaler, stream, cfg: Config, status: StageStatus,
               state, info: DistInfo) -> None:
    """last.pt: rank 0's entries at the top level (as in a 1-process run) and, under DDP, every rank's
    own stream position, RNG and temporal state in `ranks` (gathered; every rank calls this)."""
    ranks = None
    if info.world > 1:
        ranks = gather_to_main(_rank_part(stream, state), info)
    if info.is_main:
        _save(run_dir / "last.pt", model, optimizer, scheduler, scaler, stream, cfg, status, state, ranks=ranks)


def rank_entry(start: dict, info: DistInfo) -> dict:
    """This rank's stream position, RNG and temporal state of a resume point; refuses a checkpoint
    written by another number of ranks (the scenes are dealt to ranks by the world size)."""
    ranks = start.get("ranks")
    saved_world = len(ranks) if ranks else int(start.get("sampler", {}).get("world", 1))
    if saved_world != info.world:
        raise UserError(f"--resume: last.pt was written by {saved_world} rank(s), this run has {info.world}; "
                        f"resume with --nproc-per-node {saved_world} or start a new --out")
    return ranks[info.rank] if ranks else {k: start.get(k) for k in ("sampler", "rng", "stream_state")}


def _resume_point(run_dir: Path, cfg: Config, resume: bool) -> dict | None:
    if not resume:
        return None
    path = run_dir / "last.pt"
    if not path.exists():
        raise UserError(f"--resume: no checkpoint at {path}; start without --resume or name the right --out")
    start = ckpt_io.load_checkpoint(path, preset=cfg.preset)
    return start


def _restore(start: dict, own: dict, model, optimizer, scheduler, scaler, stream) -> None:
    model.load_state_dict(start["model"])
    if "optimizer" in start:
        optimizer.load_state_dict(start["optimizer"])
        scheduler.load_state_dict(start["scheduler"])
        scaler.load_state_dict(start["scaler"])
    stream.load_state_dict(own["sampler"])
    ckpt_io.set_rng_state(own["rng"])


def _write_summary(result: TrainResult) -> None:
    summary = {
        "wall_s": round(result.wall_s, 2),
        "final_checkpoint": str(result.final_checkpoint) if result.final_checkpoint else None,
        "stages": [s.__dict__ for s in result.stages],
        "last_losses": result.last_losses,
        "rca_cue_calibration": result.cue_reference,
    }
    atomic_write_text(result.run_dir / "summary.json", json.dumps(summary, indent=2))
