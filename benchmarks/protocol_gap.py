"""How much the protocol moves the planning and motion numbers on a dataroot (default: the embedded
synthetic set's mini_val), with predictions that need no model:

    python benchmarks/protocol_gap.py [--dataroot data/nuscenes-synth] [--version v1.0-mini] [--split mini_val]

Planners: the constant-velocity baseline (ego frame, from the past positions), GT as prediction in the
ego frame (what the rear-axle -> lidar conversion leaves), GT in the lidar frame (zero by construction).
Motion: GT futures as predictions, and a constant-velocity extrapolation of each GT box's velocity.
Also the gap between the rear-axle and the lidar-origin GT trajectories at 3 s. Prints a markdown table.
"""
from __future__ import annotations

import argparse

import numpy as np

from rctad.config import DETECTION_CLASSES
from rctad.data.build import load_records
from rctad.evaluation import motion as M
from rctad.evaluation import planning as P
from rctad.evaluation.protocols import motion_sparsedrive, sparsedrive, uniad, vad
from rctad.evaluation.protocols.driver import PlanEntry
from rctad.evaluation.protocols.scene import ego_future_in_lidar, load_scenes


def planning_rows(records, scenes) -> list[str]:
    cv = {r.token: PlanEntry(P.constant_velocity_plan(r.ego_history, r.ego_history_mask)) for r in records}
    gt_ego = {r.token: PlanEntry(np.asarray(r.ego_future, float)) for r in records if r.ego_future_mask.all()}
    rows = []
    for name, plans in (("constant velocity", cv), ("GT, ego frame (converted)", gt_ego)):
        ours = P.evaluate_planning(records, {t: e.plan for t, e in plans.items()}).to_dict()
        rows.append(f"| {name} | rctad (averaged) | {_h(ours['L2'])} | {_h(ours['collision'], 2)} | {ours['num_samples']} |")
        rows.append(f"| {name} | rctad (at step 2t) | {_h(ours['uniad']['L2'])} | {_h(ours['uniad']['collision'], 2)} | {ours['num_samples']} |")
        for mod in (vad, uniad, sparsedrive):
            d = mod.evaluate(scenes, plans).to_dict()
            rows.append(f"| {name} | {mod.__name__.rsplit('.', 1)[1]} | {_h(d['L2'])} | {_h(d['collision'], 2)} | {d['num_samples']} |")
    return rows


def frame_gap(records, scenes) -> tuple[float, float]:
    """Mean and max difference at 3 s between the rear-axle GT curve (ego frame) and the lidar-origin GT
    curve (lidar frame, turned onto the ego axes): the lever arm swung by the heading change."""
    by_token = {r.token: r for r in records}
    gaps = []
    for scene in scenes.values():
        for k, s in enumerate(scene.samples):
            gt_l, mask = ego_future_in_lidar(scene, k)
            rec = by_token[s.token]
            if mask.all():
                p = s.lidar_to_ego[:3, :3] @ np.array([*gt_l[5], 0.0])
                gaps.append(np.linalg.norm(p[:2] - rec.ego_future[5]))
    return float(np.mean(gaps)), float(np.max(gaps))


def motion_preds(records, mode: str):
    """Distinct scores (seeded): with tied scores the recall interpolation collapses onto one match."""
    rng = np.random.default_rng(0)
    out = {}
    for r in records:
        agents = []
        for i in range(len(r.boxes)):
            c = r.boxes.center[i, :2]
            if mode == "gt":
                m = r.agent_future_mask[i]
                fill = r.agent_future[i][m][-1] if m.any() else c
                traj = np.where(m[:, None], r.agent_future[i], fill)
            else:
                v = np.nan_to_num(r.boxes.velocity[i])
                traj = c + v[None] * 0.5 * np.arange(1, 13)[:, None]
            agents.append(M.AgentPrediction(c, float(rng.uniform(0.3, 1.0)), DETECTION_CLASSES[int(r.boxes.label[i])], np.repeat(traj[None], 6, 0)))
        out[r.token] = agents
    return out


def motion_rows(records) -> list[str]:
    rows = []
    for mode in ("gt", "cv"):
        preds = motion_preds(records, mode)
        ours = M.evaluate_motion(records, preds).to_dict()
        sd = motion_sparsedrive.evaluate(records, preds)
        for label, d in (("rctad", ours), ("sparsedrive", sd)):
            for g in ("car", "pedestrian"):
                b = d[g]
                rows.append(f"| {mode} | {label} | {g} | {_v(b['minADE'])} | {_v(b['minFDE'])} | {_v(b['MR'])} | "
                            f"{_v(b['EPA'])} | {b['num_gt']} |")
    return rows


def _v(x, digits=3) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _h(d: dict, digits=3) -> str:
    return " / ".join(_v(d[k], digits) for k in ("1s", "2s", "3s", "avg"))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dataroot", default="data/nuscenes-synth")
    ap.add_argument("--version", default="v1.0-mini")
    ap.add_argument("--split", default="mini_val")
    a = ap.parse_args()
    records = load_records(a.dataroot, a.version, a.split, use_cache=False)  # read-only on the dataroot
    scenes = load_scenes(records, a.dataroot, a.version)
    print(f"{a.dataroot} {a.version} {a.split}: {len(records)} samples")
    print("\n| plans | protocol | L2 1s / 2s / 3s / avg (m) | collision 1s / 2s / 3s / avg (%) | samples |")
    print("|---|---|---|---|---|")
    print("\n".join(planning_rows(records, scenes)))
    mean, mx = frame_gap(records, scenes)
    print(f"\nrear-axle vs lidar-origin GT at 3 s: mean {mean:.3f} m, max {mx:.3f} m")
    print("\n| predictions | protocol | class | minADE | minFDE | MR | EPA | GT |")
    print("|---|---|---|---|---|---|---|---|")
    print("\n".join(motion_rows(records)))


if __name__ == "__main__":
    main()
