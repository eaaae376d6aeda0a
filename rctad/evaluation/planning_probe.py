"""`rctad eval --planning-probe`: how much a planner's plans depend on what it sees. The same frames are
planned twice more, (1) with every camera black on every frame (the camera_crash corruption on all
frames and all cameras, no bursts) and (2) without ego status (the past ego positions fed to the
planner zeroed and marked absent, as at a scene's first frame: BEV-Planner's no-ego-status ablation),
and each is compared with the clean plans: what it does to L2 (rctad ego-frame protocol, averaged),
and to pdm-open's NC, DAC and PDMS, and how far the plans move (mean and max over frames of the mean
per-waypoint distance, metres). metrics.json's `perception_dependence` block holds both.

A planner that ignores its cameras shows a blind-camera displacement near 0 and unchanged scores.
"""
from __future__ import annotations

import dataclasses
from typing import Mapping, Sequence

import numpy as np

from rctad.data.records import SampleRecord

PROBES = ("blind_cameras", "no_ego_status")
PDM_KEYS = ("NC", "DAC", "PDMS")


def blind_schedule(seed: int):
    """camera_crash on every frame and every camera (a Schedule, as `--corrupt camera_crash` makes it)."""
    from rctad.corruptions.schedule import Schedule, SeverityRule
    return Schedule.parse(type="camera_crash", severity=SeverityRule(3), frames="all", cameras="all", seed=seed)


def without_ego_status(records: Sequence[SampleRecord]) -> list[SampleRecord]:
    """The records with their past ego positions zeroed and masked out (nothing else changes)."""
    return [dataclasses.replace(r, ego_history=np.zeros_like(np.asarray(r.ego_history, float)),
                                ego_history_mask=np.zeros(len(r.ego_history_mask), dtype=bool)) for r in records]


def displacement(clean: Mapping[str, np.ndarray], other: Mapping[str, np.ndarray], tokens: set[str] | None = None) -> dict:
    """Mean and max over the frames both planned of the mean waypoint distance (m) between two plan sets."""
    common = [t for t in clean if t in other and (tokens is None or t in tokens)]
    d = [float(np.linalg.norm(np.asarray(clean[t], float)[:6] - np.asarray(other[t], float)[:6], axis=-1).mean())
         for t in common]
    return {"mean_m": float(np.mean(d)) if d else None, "max_m": float(np.max(d)) if d else None,
            "num_frames": len(d)}


def scores(plans: Mapping[str, np.ndarray], records: Sequence[SampleRecord], dataroot, scenes,
           tokens: set[str] | None = None) -> dict:
    """L2 avg (rctad protocol) and pdm-open's NC, DAC, PDMS of one plan set (`scenes`: load_scenes')."""
    from rctad.evaluation.planning import evaluate_planning
    from rctad.evaluation.protocols import pdm_open
    from rctad.evaluation.protocols.driver import PlanEntry
    chosen = [r for r in records if tokens is None or r.token in tokens]
    l2 = evaluate_planning(chosen, plans).to_dict()["L2"]["avg"]
    pdm = pdm_open.evaluate(chosen, scenes, {t: PlanEntry(np.asarray(p, float)) for t, p in plans.items()}, dataroot,
                            references=False)
    return {"L2_avg": l2, **{k: pdm[k] for k in PDM_KEYS}}


def dependence(clean: Mapping[str, np.ndarray], probed: Mapping[str, Mapping[str, np.ndarray]],
               records: Sequence[SampleRecord], dataroot, version: str, tokens: set[str] | None = None) -> dict:
    """metrics.json `perception_dependence`: the clean scores, and per probe its scores, their change
    from clean (probe - clean) and the plan displacement."""
    from rctad.evaluation.protocols.scene import load_scenes
    scenes = load_scenes(records, dataroot, version)
    base = scores(clean, records, dataroot, scenes, tokens)
    out = {"clean": base, "tokens": None if tokens is None else "given tokens"}
    for name in PROBES:
        if name not in probed:
            continue
        s = scores(probed[name], records, dataroot, scenes, tokens)
        delta = {k: (None if s[k] is None or base[k] is None else s[k] - base[k]) for k in s}
        out[name] = {**s, "change": delta, "displacement": displacement(clean, probed[name], tokens)}
    return out
