"""The pdm-open protocol: NAVSIM v1.1's PDM score, open loop, on the key frames of a nuScenes-format
dataroot (docs/protocols.md, "pdm-open"). Per frame, the plan (6 waypoints at 2 Hz, 3 s) and the human
(GT) future are interpolated to 10 Hz, rolled out by the LQR / kinematic bicycle of
rctad.evaluation.protocols.pdm_sim from the logged initial state, and scored together, as NAVSIM scores a
submission together with its PDM-Closed reference: NC, DAC, TTC, C, EP and
PDMS = NC x DAC x (5 TTC + 5 EP + 2 C) / 12. Where NAVSIM's reference is PDM-Closed, ours is the human
future, and EP's centreline is the human's path (the box centres of the GT future, extended straight
beyond both ends): a nuScenes frame has no route.

A frame is scored when its 6 GT future steps are valid and it has a plan; `tokens` restricts the frames
(a named subset; None = all). The block carries per-frame values, their means, and the same scores for
the constant-velocity baseline and for the GT plan itself (which must score NC = DAC = 1 on clean data).
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
from shapely.geometry import LineString

from rctad.data.records import SampleRecord
from rctad.evaluation.planning import constant_velocity_plan, trajectory_yaw
from rctad.evaluation.protocols import pdm_comfort, pdm_rules, pdm_sim, pdm_world
from rctad.evaluation.protocols.common import STEPS
from rctad.evaluation.protocols.driver import PlanEntry
from rctad.evaluation.protocols.scene import ProtocolScene

REFERENCE = ("NAVSIM v1.1 pdm_score.py / PDMScorer / PDMSimulator (autonomousvision/navsim), "
             "open loop on nuScenes key frames")
LABEL = "pdm-open (NAVSIM v1.1 PDM score, 3 s LQR rollout, human reference for EP)"
METRICS = ("NC", "DAC", "TTC", "EP", "C", "PDMS")
CENTERLINE_EXTENSION = 100.0   # [m] the human path is extended straight by this much at both ends
N_SIM = int(round(STEPS * pdm_sim.PLAN_DT / pdm_sim.DT))  # 30 steps of 0.1 s


def rollout(plan_xy: np.ndarray, initial: np.ndarray) -> np.ndarray:
    """(P, 6, 2) ego-frame plans -> (P, 31, 11) simulated states."""
    refs = np.stack([pdm_sim.interpolate_poses(pdm_sim.plan_poses(p, trajectory_yaw(p))) for p in plan_xy])
    return pdm_sim.simulate(refs, initial)


def centerline(gt_xy: np.ndarray) -> LineString:
    """(6, 2) GT rear-axle future -> the human path of box centres, current centre first, extended."""
    yaw = np.concatenate([[0.0], trajectory_yaw(gt_xy)])
    pts = np.concatenate([np.zeros((1, 2)), gt_xy])
    pts = pts + pdm_rules.REAR_AXLE_TO_CENTER * np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-3])
    pts = pts[keep]
    if len(pts) < 2:
        pts = np.array([pts[0], pts[0] + [1.0, 0.0]])
    head = pts[0] - CENTERLINE_EXTENSION * _unit(pts[1] - pts[0])
    tail = pts[-1] + CENTERLINE_EXTENSION * _unit(pts[-1] - pts[-2])
    return LineString(np.concatenate([[head], pts, [tail]]))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def score_batch(states: np.ndarray, world: pdm_rules.World, line: LineString) -> dict[str, np.ndarray]:
    """(P, 31, 11) simulated states, index 0 the reference -> {metric: (P,)} (PDMScorer.score_proposals)."""
    coords = pdm_rules.ego_coords(states)
    areas = pdm_rules.ego_areas(coords, world)
    nc = pdm_rules.no_at_fault_collision(states, coords, areas, world)
    dac = pdm_rules.drivable_area_compliance(areas)
    ttc = pdm_rules.time_to_collision(states, coords, areas, world, pdm_sim.DT)
    ep = pdm_rules.ego_progress(pdm_rules.raw_progress(coords, line), nc * dac)
    c = pdm_comfort.is_comfortable(states, pdm_sim.DT)
    return {"NC": nc, "DAC": dac, "TTC": ttc, "EP": ep, "C": c, "PDMS": pdm_rules.pdm_score(nc, dac, ttc, ep, c)}


def score_frame(plan_xy: np.ndarray, record: SampleRecord, world: pdm_rules.World) -> dict[str, float]:
    """One plan (6, 2) ego frame against the record's GT future: the plan's six scores."""
    gt = np.asarray(record.ego_future, float)[:STEPS]
    states = rollout(np.stack([gt, plan_xy]), pdm_world.initial_state(record))
    out = score_batch(states, world, centerline(gt))
    return {k: float(v[1]) for k, v in out.items()}


def lidar_plan_to_ego(plan: np.ndarray, lidar_to_ego: np.ndarray) -> np.ndarray:
    """(T, 2) lidar-origin waypoints (current lidar frame) -> (T, 2) rear-axle waypoints (ego frame): the
    inverse of common.ego_plan_to_lidar, the lever arm turned by the path's own heading."""
    pts = np.concatenate([plan, np.full((len(plan), 1), 0.0)], axis=1) @ lidar_to_ego[:3, :3].T + lidar_to_ego[:3, 3]
    origins = pts[:, :2]
    yaw = trajectory_yaw(origins)
    arm = lidar_to_ego[:2, 3]
    c, s = np.cos(yaw), np.sin(yaw)
    return origins - np.stack([c * arm[0] - s * arm[1], s * arm[0] + c * arm[1]], axis=1)


def ego_plans(plans: Mapping[str, PlanEntry], scenes: Mapping[str, ProtocolScene]) -> dict[str, np.ndarray]:
    """token -> (6, 2) rear-axle ego-frame plan, lidar-frame rows converted (lidar_plan_to_ego)."""
    lidar = {s.token: s.lidar_to_ego for scene in scenes.values() for s in scene.samples}
    out = {}
    for token, e in plans.items():
        plan = np.asarray(e.plan, float)[:STEPS]
        out[token] = lidar_plan_to_ego(plan, lidar[token]) if e.frame == "lidar" and token in lidar else plan
    return out


def _means(rows: list[dict]) -> dict:
    return {k: (float(np.mean([r[k] for r in rows])) if rows else None) for k in METRICS}


def evaluate(records: Sequence[SampleRecord], scenes: Mapping[str, ProtocolScene], plans: Mapping[str, PlanEntry],
             dataroot, tokens: set[str] | None = None, references: bool = True) -> dict:
    """metrics.json protocols.planning["pdm-open"] (module doc); `references=False` leaves out the
    constant-velocity and GT-plan scores (their blocks are then absent)."""
    by_token = {s.token: (scene, k) for scene in scenes.values() for k, s in enumerate(scene.samples)}
    rows, cv_rows, gt_rows, skipped, missing = [], [], [], 0, 0
    for rec in records:
        if tokens is not None and rec.token not in tokens:
            continue
        if not np.asarray(rec.ego_future_mask, bool)[:STEPS].all() or len(rec.ego_future_mask) < STEPS:
            skipped += 1
            continue
        entry = plans.get(rec.token)
        if entry is None:
            missing += 1
            continue
        scene, k = by_token[rec.token]
        world = pdm_world.add_map(pdm_world.agent_world(scene, k, rec.ego_to_global, N_SIM + max(pdm_rules.TTC_STEPS)),
                                  dataroot, rec.location, rec.ego_to_global)
        plan = np.asarray(entry.plan, float)[:STEPS]
        if entry.frame == "lidar":
            plan = lidar_plan_to_ego(plan, scene.samples[k].lidar_to_ego)
        rows.append({"sample_token": rec.token, **score_frame(plan, rec, world)})
        if references:
            cv = constant_velocity_plan(rec.ego_history, rec.ego_history_mask, STEPS)
            cv_rows.append(score_frame(cv, rec, world))
            gt_rows.append(score_frame(np.asarray(rec.ego_future, float)[:STEPS], rec, world))
    refs = {"baseline_cv": _means(cv_rows), "gt_plan": _means(gt_rows)} if references else {}
    return {"protocol": LABEL, "reference": REFERENCE, "frame": "ego (rear axle)", "horizon_s": N_SIM * pdm_sim.DT,
            **_means(rows), "per_frame": rows, **refs, "subset": None if tokens is None else "given tokens",
            "num_samples": len(rows), "num_skipped": skipped, "num_missing": missing}

