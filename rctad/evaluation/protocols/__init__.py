"""Named evaluation protocols: each computes planning (and, where the reference defines it, motion)
exactly as one reference codebase does, in that codebase's frame (docs/protocols.md).

    vad          VAD / ST-P3 metric_stp3 (the paper's Table I protocol; the default)
    uniad        UniAD PlanningMetric in its test loop
    sparsedrive  SparseDrive planning_eval, and its motion evaluation
    pdm-open     NAVSIM v1.1's PDM score (NC, DAC, TTC, EP, C, PDMS), open loop on the key frames
    bev-planner-curb  BEV-Planner's curb collision rate (plans crossing road boundaries) at 1 / 2 / 3 s
    rctad        the toolkit's own ego-frame definitions (metrics.json "planning" and "motion" blocks)

`PROTOCOLS` is their table, one row per name: what it scores of the planning file and of the motion
file (the task table's files, rctad/evaluation/tasks.py; a protocol is no task of its own: it scores
another task's predictions in a reference's way, and its console lines and report rows are
protocols/summary.py's and rctad.reports.table_planning's). `evaluate_protocols` returns metrics.json's
"protocols" block: {"default", "planning": {name: block}, "motion": {name: block}}; every block names
its protocol and its reference.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

from rctad.errors import UserError


@dataclass(frozen=True)
class Protocol:
    """One reference protocol: what it scores of the planning.jsonl plans (token -> driver.PlanEntry) and
    of the motion.jsonl agents, each into its entry of metrics.json's "protocols" block (None: it does not
    score that file)."""

    name: str
    planning: Callable[[Any], dict] | None = None   # (ProtocolInputs) -> protocols.planning[name]
    motion: Callable[[Any], dict] | None = None     # (ProtocolInputs) -> protocols.motion[name]


@dataclass
class ProtocolInputs:
    records: Sequence
    dataroot: Any
    version: str
    plans: Mapping | None
    motion_preds: Mapping | None
    scenes: dict | None = None     # rctad.evaluation.protocols.scene.load_scenes, loaded once for the plans


def _reference(module: str) -> Callable[[ProtocolInputs], dict]:
    """vad / uniad / sparsedrive: `<module>.evaluate(scenes, plans).to_dict()`."""
    def score(x: ProtocolInputs) -> dict:
        from rctad.evaluation.protocols import sparsedrive, uniad, vad
        return {"vad": vad, "uniad": uniad, "sparsedrive": sparsedrive}[module].evaluate(x.scenes, x.plans).to_dict()
    return score


def _pdm_open(x: ProtocolInputs) -> dict:
    from rctad.evaluation.protocols import pdm_open
    return pdm_open.evaluate(x.records, x.scenes, x.plans, x.dataroot)


def _curb(x: ProtocolInputs) -> dict:
    from rctad.evaluation.protocols import curb, pdm_open
    return curb.evaluate(x.records, pdm_open.ego_plans(x.plans, x.scenes), x.dataroot)


def _sparsedrive_motion(x: ProtocolInputs) -> dict:
    from rctad.evaluation.protocols import motion_sparsedrive
    return motion_sparsedrive.evaluate(x.records, x.motion_preds)


PROTOCOLS: tuple[Protocol, ...] = (
    Protocol("vad", planning=_reference("vad")),
    Protocol("uniad", planning=_reference("uniad")),
    Protocol("sparsedrive", planning=_reference("sparsedrive"), motion=_sparsedrive_motion),
    Protocol("pdm-open", planning=_pdm_open),
    Protocol("bev-planner-curb", planning=_curb),
    Protocol("rctad"),   # the task table's own "planning" and "motion" blocks (rctad/evaluation/tasks.py)
)
PLANNING = tuple(p.name for p in PROTOCOLS if p.planning is not None)
MOTION = tuple(p.name for p in PROTOCOLS if p.motion is not None)
NAMES = tuple(p.name for p in PROTOCOLS)
DEFAULT = "vad"
_BY_NAME = {p.name: p for p in PROTOCOLS}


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
    """Score the named protocols (`PROTOCOLS`), in the order named; `plans` (token -> driver.PlanEntry) /
    `motion_preds` None: not scored."""
    out = {"default": DEFAULT, "planning": {}, "motion": {}}
    x = ProtocolInputs(records, dataroot, version, plans, motion_preds)
    wanted = [_BY_NAME[n] for n in names if n in PLANNING]
    if plans is not None and wanted:
        from rctad.evaluation.protocols.scene import load_scenes
        x.scenes = load_scenes(records, dataroot, version)
        for p in wanted:
            out["planning"][p.name] = p.planning(x)
    if motion_preds is not None:
        for p in (_BY_NAME[n] for n in names if n in MOTION):
            out["motion"][p.name] = p.motion(x)
    return out
