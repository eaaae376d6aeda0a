"""From `rctad ablate` flags to variants, a corruption schedule and a retraining function."""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from rctad.ablation import variants as ablation
from rctad.errors import UserError

if TYPE_CHECKING:
    from rctad.corruptions.schedule import Schedule


def build_variants(*, no_filo: bool, no_rca: bool, tau: str | None, alpha_sweep: bool, components: bool) -> list:
    variants = []
    if no_filo:
        variants.append(ablation.no_filo())
    if no_rca:
        variants.append(ablation.no_rca())
    if tau:
        variants += ablation.tau_sweep(ablation.parse_floats(tau, "--tau"))
    if alpha_sweep:
        variants += ablation.alpha_sweep()
    if components:
        variants += ablation.component_variants()
    if not variants:
        raise UserError("choose at least one ablation: --no-filo, --no-rca, --tau 0.65,0.75,0.85, --alpha-sweep or --components")
    if not any(v.name in ("rca_filo", "alpha_default", "full") for v in variants) and not tau:
        variants.append(ablation.Variant("default", "VII", {}, description="the checkpoint as trained (reference row)"))
    return variants


def around_checkpoint_alphas(variants: list, checkpoint: Path) -> list:
    """Table IX's rows moved around the checkpoint's own Eq. 2 weights (`rca.alphas` of its config: the
    fit of rctad/train/calibrate.py, or the paper's) rather than the paper's defaults."""
    if not any(v.table == "IX" for v in variants):
        return variants
    from rctad.runtime.checkpoint import load_checkpoint
    alphas = tuple(float(a) for a in load_checkpoint(checkpoint)["config"]["rca"]["alphas"])
    others = [v for v in variants if v.table != "IX"]
    return others + ablation.alpha_sweep(alphas)


def corruption_for(corrupt: str | None, severity: str, frames: str, cameras: str, seed: int = 0) -> "Schedule | None":
    """The schedule every variant is evaluated under (None: clean); `severity` (`--severity`, one level
    such as '3') is parsed here, once, by `corruptions.request.parse_severity` (the parser of `rctad
    eval --severity`), and refused even without `corrupt`."""
    from rctad.corruptions.request import parse_severity
    level = parse_severity(severity)
    if corrupt is None:
        return None
    from rctad.corruptions.schedule import Schedule, SeverityRule
    return Schedule.parse(type=corrupt, severity=SeverityRule(level), frames=frames, cameras=cameras, seed=seed)


def train_variant(checkpoint: str | None, device: str):
    """Retrain a learned variant with the checkpoint's config plus the variant's overrides."""
    def run(overrides: dict, run_dir: Path) -> Path:
        from rctad.config import config_from_dict
        from rctad.runtime.checkpoint import load_checkpoint
        from rctad.train.loop import train

        base = config_from_dict(load_checkpoint(checkpoint)["config"])
        cfg = base.with_overrides(overrides)
        return train(cfg, run_dir, device=device, show_progress=False).final_checkpoint
    return run

