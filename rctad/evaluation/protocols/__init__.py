"""Named evaluation protocols: each computes planning (and, where the reference defines it, motion)
exactly as one reference codebase does, in that codebase's frame (docs/protocols.md).

    vad          VAD / ST-P3 metric_stp3 (the paper's Table I protocol; the default)
    uniad        UniAD PlanningMetric in its test loop
    sparsedrive  SparseDrive planning_eval, and its motion evaluation
    pdm-open     NAVSIM v1.1's PDM score (NC, DAC, TTC, EP, C, PDMS), open loop on the key frames
    bev-planner-curb  BEV-Planner's curb collision rate (plans crossing road boundaries) at 1 / 2 / 3 s
    rctad        the toolkit's own ego-frame definitions (metrics.json "planning" and "motion" blocks)

`evaluate_protocols` returns metrics.json's "protocols" block: {"default", "planning": {name: block},
"motion": {name: block}}; every block names its protocol and its reference.
"""
from __future__ import annotations

from typing import Mapping, Sequence

from rctad.errors import UserError

PLANNING = ("vad", "uniad", "sparsedrive", "pdm-open", "bev-planner-curb")
MOTION = ("sparsedrive",)
NAMES = ("vad", "uniad", "sparsedrive", "pdm-open", "bev-planner-curb", "rctad")
DEFAULT = "vad"


def parse_protocols(text: str | Sequence[str] | None) -> tuple[str, ...]:
    """'vad,uniad' -> ('vad', 'uniad'); 'all' -> every name; unknown names are refused in one line."""
    if text is None:
        return (DEFAULT,)
    items = text.split(",") if isinstance(text, str) else list(text)
    names = tuple(dict.fromkeys(n.strip().lower() for n in items if n.strip()))
    if names == ("all",):
        return NAMES
    bad = [n for n in names if n not in NAMES]
    if bad or not names:
        raise UserError(f"unknown protocol '{','.join(bad) or text}'; use one or more of {', '.join(NAMES)} "
                        f"(comma-separated) or 'all'")
    return names


def evaluate_protocols(names: Sequence[str], records, dataroot, version: str,
                       plans: Mapping | None, motion_preds: Mapping | None) -> dict:
    """Score the named protocols; `plans` (token -> driver.PlanEntry) / `motion_preds` None: not scored."""
    out = {"default": DEFAULT, "planning": {}, "motion": {}}
    wanted = [n for n in names if n in PLANNING]
    if plans is not None and wanted:
        from rctad.evaluation.protocols import sparsedrive, uniad, vad
        from rctad.evaluation.protocols.scene import load_scenes
        scenes = load_scenes(records, dataroot, version)
        impl = {"vad": vad, "uniad": uniad, "sparsedrive": sparsedrive}
        for n in wanted:
            if n == "pdm-open":
                from rctad.evaluation.protocols import pdm_open
                out["planning"][n] = pdm_open.evaluate(records, scenes, plans, dataroot)
            elif n == "bev-planner-curb":
                from rctad.evaluation.protocols import curb, pdm_open
                out["planning"][n] = curb.evaluate(records, pdm_open.ego_plans(plans, scenes), dataroot)
            else:
                out["planning"][n] = impl[n].evaluate(scenes, plans).to_dict()
    if motion_preds is not None and any(n in MOTION for n in names):
        from rctad.evaluation.protocols import motion_sparsedrive
        out["motion"]["sparsedrive"] = motion_sparsedrive.evaluate(records, motion_preds)
    return out
