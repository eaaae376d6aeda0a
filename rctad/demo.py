"""`rctad demo`: the embedded default in one command.

Writes the synthetic nuScenes-format set if absent, trains the tiny preset within its CPU budget,
evaluates it clean and over a corruption grid with RCA on and off, runs the no-FILO / no-RCA / tau
ablations, measures runtime, and writes the markdown report. `quick` shrinks every budget so the
whole chain runs in a few minutes (what the test suite exercises); the numbers it gives are then
those of an under-trained model, and the report says how many steps trained it.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from rctad.config import build_config


@dataclass(frozen=True)
class DemoPlan:
    stage1_steps: int
    stage2_steps: int
    time_budget_s: float
    corruptions: str          # comma-separated types for the grid
    severities: tuple[int, ...]
    taus: tuple[float, ...]
    frames: str               # schedule of the grid: intermittent degradation, as RCA's claim needs
    bench_iters: int


# Budget arithmetic (2 CPU cores): training <= 6 min; one evaluation of the 80 mini_val samples
# ~35-55 s; 10 grid runs + 3 ablation runs (two more are reused from the grids) ~8 min.
FULL = DemoPlan(stage1_steps=260, stage2_steps=130, time_budget_s=360.0,
                corruptions="motion_blur,low_light", severities=(2, 4),
                taus=(0.65, 0.75, 0.85), frames="bursts:4:10", bench_iters=10)
QUICK = DemoPlan(stage1_steps=6, stage2_steps=4, time_budget_s=120.0,
                 corruptions="motion_blur", severities=(2, 4), taus=(0.75, 0.85), frames="bursts:2:4", bench_iters=2)


def run_demo(out: str | Path = "runs/demo", *, quick: bool = False, dataroot: str | None = None,
             overrides: dict | None = None, device: str = "auto",
             log: Callable[[str], None] = print) -> Path:
    """Every step of the module docstring; returns the report's path."""
    from rctad.ablation import no_filo, no_rca, tau_sweep
    from rctad.ablation.run import run_ablation
    from rctad.evaluation.bench import run_bench
    from rctad.evaluation.grid import GridSpec, evaluate_grid
    from rctad.evaluation.runner import EvalRequest
    from rctad.reports.markdown import write_report
    from rctad.train.loop import train

    plan = QUICK if quick else FULL
    out = Path(out)
    t0 = time.monotonic()
    sets = {**(overrides or {}), "train.stage1_steps": plan.stage1_steps, "train.stage2_steps": plan.stage2_steps}
    if dataroot:
        sets["data.dataroot"] = dataroot
    cfg = build_config("tiny", overrides=sets)

    log(f"[1/5] training the tiny preset (budget {plan.time_budget_s:.0f} s) -> {out / 'train'}")
    result = train(cfg, out / "train", time_budget_s=plan.time_budget_s, device=device)
    checkpoint = result.final_checkpoint
    base = EvalRequest(checkpoint=checkpoint, out=out, device=device)

    spec = GridSpec(corrupt=plan.corruptions, severities=plan.severities, frames=plan.frames)
    log(f"[2/5] corruption grid with RCA ({plan.corruptions} x severities {plan.severities}, frames {plan.frames})")
    evaluate_grid(dataclasses.replace(base, out=out / "grid_rca", name="RCT-AD"), spec, on_condition=lambda t: log(f"      {t}"))
    log("[3/5] the same grid with RCA off")
    evaluate_grid(dataclasses.replace(base, out=out / "grid_no_rca", name="RCT-AD (no RCA)", overrides={"rca.enabled": False}),
                  spec, on_condition=lambda t: log(f"      {t}"))
    # The ablations run under the grid's strongest condition of its first corruption (RCA only acts
    # on unreliable frames); the no-RCA and tau = 0.85 rows are the grid runs of that condition.
    name, severity = plan.corruptions.split(",")[0], max(plan.severities)
    tag = f"{name}-s{severity}"
    log(f"[4/5] ablations under {tag} ({plan.frames}): no FILO, no RCA, tau sweep")
    from rctad.evaluation.grid import schedule_for
    ablate_base = dataclasses.replace(base, out=out / "ablate", corruption=schedule_for(spec, name, severity, base.seed),
                                      corruption_info={"type": name, "severity": severity, "frames": plan.frames,
                                                       "cameras": spec.cameras, "seed": base.seed})
    reuse = {"no_rca": out / "grid_no_rca" / tag, f"tau_{0.85:.2f}": out / "grid_rca" / tag}
    run_ablation(ablate_base, [no_filo(), no_rca(), *tau_sweep(list(plan.taus))], reuse=reuse,
                 on_variant=lambda v: log(f"      {v.name}"))
    run_bench(checkpoint, out / "bench", iters=plan.bench_iters, device=device)
    log("[5/5] writing the report")
    report = write_report([out / "grid_rca", out / "grid_no_rca", out / "ablate", out / "bench"], out / "report.md")
    log(f"done in {time.monotonic() - t0:.0f} s")
    return report
