"""`rctad demo`: the embedded default in one command, on a model that sees.

Writes the synthetic nuScenes-format set if absent, then:
  1-2 evaluates the shipped model (rctad/zoo.py) clean and over a corruption grid of sensor faults
      and image degradations in bursts; its clean run also with the pdm-open and curb protocols, the
      planning probe (blind cameras, no ego status) and its planning on the hard frames, the ego-status
      MLP baseline (no images) beside it; then the sensor faults again with RCA's routing off (tau 0);
  3   runs the no-FILO / no-RCA / tau ablations on it under the camera crash bursts;
  4   trains the tiny preset from scratch for a short budget, to show that training works (the report
      shows its steps and draws its loss curve; with `--quick`, its weights are the model evaluated);
  5   measures runtime (Table X, in a fresh `rctad bench` process, so that its peak memory is the
      model's) and writes the markdown report.
Steps 1-4's evaluations share one encoder cache (rctad/runtime/encoder_cache.py: the routing-off grid and
the ablations run no encoder pass of their own) and score in a worker process beside the next
inference (rctad/evaluation/overlap.py); both leave every number as an evaluation alone gives it.
Without a shipped model (an installation that lacks rctad/weights) the short run's weights stand in
for it and the log says so. `quick` shrinks every budget so the whole chain runs in a few minutes
(what the test suite exercises) and evaluates the short run's weights unless `model` is given (the
shipped model's own test is tests/test_zoo.py).
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

from rctad.config import RCAConfig, build_config


@dataclass(frozen=True)
class DemoPlan:
    stage1_steps: int         # the short training run
    stage2_steps: int
    time_budget_s: float
    corruptions: str          # comma-separated types for the grid
    routing_off: str          # the grid's conditions run again with RCA's routing off (tau 0)
    severities: tuple[int, ...]
    taus: tuple[float, ...]
    alpha_sweep: bool
    ablate_on: str            # a routing-off condition's type: the ablations run under it (its top level)
    frames: str               # schedule of the grid: intermittent degradation, as RCA's claim needs
    bench_iters: int
    settle_frames: tuple[int, int]   # the short run's `train.bn_frames` / `train.calibration_frames` (a --set wins)
    ego_mlp_steps: int = 2000        # the ego-status MLP baseline's training steps (`rctad baseline`'s default)


FULL = DemoPlan(stage1_steps=12, stage2_steps=8, time_budget_s=45.0, settle_frames=(8, 8),   # stage 1 ends by its
                # steps: the BatchNorm and calibration pass after it would otherwise eat stage 2's share
                corruptions="camera_crash:5,frame_lost:4,motion_blur,low_light", severities=(4,),
                routing_off="camera_crash:5,frame_lost:4",   # the faults issue 34's routing on/off targets name
                taus=(0.0, 0.85), alpha_sweep=False, ablate_on="camera_crash", frames="bursts:4:10",   # both grids'
                # runs (routing off and on); the sweep of Table VIII is `rctad ablate --tau 0.65,0.75,0.85`'s
                bench_iters=10)   # the alpha sweep (Table IX, 10 evaluations) is `rctad ablate --alphas`'s
DATA_KEYS = ("data.dataroot", "data.version", "data.train_split", "data.val_split")
QUICK = DemoPlan(stage1_steps=6, stage2_steps=4, time_budget_s=120.0, settle_frames=(8, 8), corruptions="motion_blur", severities=(2, 4),
                 routing_off="motion_blur:4", taus=(0.0, 0.85), alpha_sweep=False, ablate_on="motion_blur",
                 frames="bursts:2:4", bench_iters=2,
                 ego_mlp_steps=50)


PROBE_PROTOCOLS = ("vad", "pdm-open", "bev-planner-curb")   # the clean planning run's protocols
ROUTING_OFF = "grid_routing_off"   # the second grid: RCA with tau 0 (Algorithm 1 accepts every frame)


def run_demo(out: str | Path = "runs/demo", *, quick: bool = False, dataroot: str | None = None,
             overrides: Mapping[str, Any] | None = None, device: str = "auto", model: str | None = None,
             log: Callable[[str], None] = print) -> Path:
    """Every step of the module docstring; returns the report's path. `model`: a shipped model's name
    or a checkpoint path to evaluate (default: the shipped `tiny-synth-2`)."""
    from rctad.evaluation.bench import run_bench_fresh
    from rctad.evaluation.overlap import overlapped_scoring
    from rctad.evaluation.request import EvalRequest
    from rctad.runtime.encoder_cache import shared_encoder_outputs
    from rctad.reports.markdown import write_report
    from rctad.train.loop import train
    from rctad.zoo import DEFAULT_SHIPPED, resolve_checkpoint, shipped_names

    plan = QUICK if quick else FULL
    out = Path(out)
    t0 = time.monotonic()
    sets = {"train.bn_frames": plan.settle_frames[0], "train.calibration_frames": plan.settle_frames[1],
            **(overrides or {}), "train.stage1_steps": plan.stage1_steps, "train.stage2_steps": plan.stage2_steps}
    if dataroot:
        sets["data.dataroot"] = dataroot
    data_sets = {k: v for k, v in sets.items() if k in DATA_KEYS}   # where, not how: any model takes these
    cfg = build_config("tiny", overrides=sets)

    log(f"[1/5] short training run: the tiny preset from scratch (budget {plan.time_budget_s:.0f} s) -> {out / 'train'}")
    result = train(cfg, out / "train", overwrite=True, time_budget_s=plan.time_budget_s, device=device)
    short = result.final_checkpoint
    log(f"      {'+'.join(str(s.step) for s in result.stages)} steps in {result.wall_s:.0f} s")
    with shared_encoder_outputs(), overlapped_scoring():   # one encoder pass per distinct frame; scoring beside inference
        runs = [out / "train"]   # the short run shows in the report by its steps and loss curve, not scored
        if model or (not quick and DEFAULT_SHIPPED in shipped_names()):   # --quick: the chain on the short run
            resolved = resolve_checkpoint(model or DEFAULT_SHIPPED)
            checkpoint, label = resolved.path, (resolved.card.name if resolved.card else str(resolved.path))
            log(f"      {resolved.why}")
        else:
            checkpoint, label = short, "short training run"
            log("      --quick: the short run's weights stand in for the shipped model" if quick and shipped_names()
                else "      no shipped model in this installation: the short run's weights stand in for it")
        base = EvalRequest(checkpoint=checkpoint, out=out, device=device, overrides=data_sets,
                           overwrite=True)   # a demo rerun replaces its own parts, each as a whole
        grids = _grids(base, plan, label, out, log)
        runs.append(_ego_mlp(out, data_sets, plan, log))
        _ablations(base, plan, out, log)
    run_bench_fresh(checkpoint, out / "bench", iters=plan.bench_iters, device=device, overrides=data_sets,
                    overwrite=True)   # its own process: Table X's peak memory is the model's, not the grids' caches
    log("[5/5] writing the report")
    report = write_report([*grids, *runs, out / "ablate", out / "bench"], out / "report.md")
    log(f"done in {time.monotonic() - t0:.0f} s")
    return report


def _grids(base, plan: DemoPlan, label: str, out: Path, log) -> list[Path]:
    from rctad.evaluation.grid import evaluate_grid
    from rctad.evaluation.grid_spec import GridSpec
    spec = GridSpec(corrupt=plan.corruptions, severities=plan.severities, frames=plan.frames)
    log(f"[2/5] {label}: corruption grid with RCA ({plan.corruptions} x severities {plan.severities}, frames {plan.frames});"
        f" clean also with pdm-open, the curb rate, the planning probe and the hard frames")
    evaluate_grid(dataclasses.replace(base, out=out / "grid_rca", name=label), spec, on_condition=lambda t: log(f"      {t}"),
                  clean_extras=dict(protocols=PROBE_PROTOCOLS, planning_probe=True, subset="hard"))
    log(f"[3/5] {label}: {plan.routing_off} again with RCA's routing off (tau 0: every frame accepted as it is)")
    evaluate_grid(dataclasses.replace(base, out=out / ROUTING_OFF, name=f"{label} (routing off, tau 0)",
                                      overrides={**base.overrides, "rca.tau": 0.0}),
                  routing_off_spec(plan), include_clean=False, on_condition=lambda t: log(f"      {t}"))
    return [out / "grid_rca", out / ROUTING_OFF]


def routing_off_spec(plan: DemoPlan):
    """The routing-off grid's conditions: those of `plan.routing_off`, with the RCA grid's frames."""
    from rctad.evaluation.grid_spec import GridSpec
    return GridSpec(corrupt=plan.routing_off, severities=plan.severities, frames=plan.frames)


def _ego_mlp(out: Path, data_sets: dict, plan: DemoPlan, log) -> Path:
    """The ego-status MLP baseline (no images) on the same frames, with the clean run's protocols and
    the hard frames: the planning rows the model must beat (docs/protocols.md)."""
    from rctad.baselines.run import BaselineRequest, run_ego_mlp
    log("      ego-status MLP baseline (no images): planning on the same frames")
    run_ego_mlp(BaselineRequest(out=out / "ego_mlp", dataroot=data_sets.get("data.dataroot"),
                                version=data_sets.get("data.version"), train_split=data_sets.get("data.train_split"),
                                split=data_sets.get("data.val_split"), steps=plan.ego_mlp_steps,
                                protocols=PROBE_PROTOCOLS, subset="hard", overwrite=True))
    return out / "ego_mlp"


def _ablations(base, plan: DemoPlan, out: Path, log) -> None:
    """No FILO, no RCA, tau and alpha under the strongest level of `plan.ablate_on`, a condition of both
    grids (RCA acts on unreliable frames only): its tau-0 and default-tau rows are those grids' runs."""
    from rctad.ablation import alpha_sweep, no_filo, no_rca, tau_sweep
    from rctad.ablation.run import run_ablation
    from rctad.evaluation.grid_spec import condition_tag
    spec, name = routing_off_spec(plan), plan.ablate_on
    severity = max(s for n, s in spec.conditions() if n == name)
    tag = condition_tag(name, severity)
    log(f"[4/5] ablations under {tag} ({plan.frames}): no FILO, no RCA, tau {', '.join(map(str, plan.taus))}" + (", alpha sweep" if plan.alpha_sweep else ""))
    ablate_base = dataclasses.replace(base, out=out / "ablate", corruption=spec.schedule(name, severity, base.seed))
    default_tau = tau_sweep([RCAConfig().tau])[0].name   # the grids ran at the default tau and at 0: their runs are those rows
    reuse = {default_tau: out / "grid_rca" / tag, tau_sweep([0.0])[0].name: out / ROUTING_OFF / tag}
    variants = [no_filo(), no_rca(), *tau_sweep(list(plan.taus)), *(alpha_sweep() if plan.alpha_sweep else [])]
    run_ablation(ablate_base, variants, reuse=reuse, on_variant=lambda v: log(f"      {v.name}"))
