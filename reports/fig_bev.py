"""The BEV figure in the manner of the paper's Fig. 6: predicted segmentation underlay, vector map,
predicted boxes (GT dashed where the dataroot has annotations), agent motion, and the ego plan for
each driving command, all in the sample's ego frame shown forward-up, left on the left."""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Patch, Polygon

from rctad.config import SEG_CLASSES
from rctad.geometry import apply_transform, bev_to_image, box_footprint, invert_transform
from rctad.reports.dataroot import Box, Dataroot, SampleView, submission_boxes
from rctad.reports.figure_files import Figure, save, slug
from rctad.reports.predictions import (command_name, jsonl_by_token, map_label, plans_by_command,
                                       segmentation_by_token, submission_results)
from rctad.reports.runs import Run, RunSet

MIN_SCORE = 0.3
VIEW = 40.0                  # metres shown on each side of the ego
EGO_WL = (1.85, 4.084)       # ego footprint (w, l), as the collision metric uses it
MAP_COLOURS = {"ped_crossing": "tab:cyan", "divider": "dimgray", "boundary": "black"}
SEG_COLOURS = {"drivable_area": (0.85, 0.85, 0.85), "walkway": (0.93, 0.87, 0.78), "ped_crossing": (0.75, 0.9, 0.95)}
PLAN_COLOURS = {"turn_right": "tab:red", "turn_left": "tab:blue", "go_straight": "tab:green"}
CLASS_COLOURS = {"car": "tab:blue", "truck": "navy", "bus": "teal", "trailer": "slateblue",
                 "construction_vehicle": "olive", "pedestrian": "tab:red", "motorcycle": "tab:pink",
                 "bicycle": "magenta", "barrier": "dimgray", "traffic_cone": "saddlebrown"}  # none orange: motion is
MAX_RUNS = 2


def to_screen(xy: np.ndarray) -> np.ndarray:
    """Ego (N, 2) x forward, y left -> display (N, 2): right is -y, up is +x."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return np.stack([-xy[:, 1], xy[:, 0]], axis=1)


def pick_sample(run: Run) -> str | None:
    """The sample with the most confident predicted boxes (ties: the earliest in planning order)."""
    planning = jsonl_by_token(run.predictions / "planning.jsonl")
    detections = submission_results(run.predictions / "detection.json")
    tokens = list(planning) or list(detections)
    if not tokens:
        return None
    counts = [sum(b.get("detection_score", 0) >= MIN_SCORE for b in detections.get(t, [])) for t in tokens]
    return tokens[int(np.argmax(counts))]


def sample_view(run: Run, token: str) -> SampleView | None:
    """The dataroot's view of `token` (ego pose, cameras, GT), or None without a readable dataroot."""
    if not run.dataroot or not run.version:
        return None
    root = Dataroot(run.dataroot, run.version)
    return root.sample(token) if root.exists else None


def _ego_boxes(boxes: list[Box], ego_to_global: np.ndarray) -> list[tuple[np.ndarray, str]]:
    """Global boxes -> (footprint (4, 2) in the ego frame, name)."""
    g2e = invert_transform(ego_to_global)
    ego_yaw = np.arctan2(ego_to_global[1, 0], ego_to_global[0, 0])
    out = []
    for b in boxes:
        c = apply_transform(g2e, b.center[None])[0]
        out.append((box_footprint(c[:2], (b.wlh[0], b.wlh[1]), b.yaw - ego_yaw), b.name))
    return out


def _draw_segmentation(ax, run: Run, token: str) -> list[Patch]:
    """Predicted BEV masks as a shaded underlay; returns legend proxies for the classes drawn."""
    seg = segmentation_by_token(run.predictions / "segmentation.npz")
    if seg is None or token not in seg[0]:
        return []
    masks, (rng, _, _) = seg
    proxies = []
    for cls, colour in SEG_COLOURS.items():
        mask = bev_to_image(masks[token][SEG_CLASSES.index(cls)] > 0)   # (Hb, Wb) forward up, left left
        if not mask.any():
            continue
        rgba = np.zeros(mask.shape + (4,))
        rgba[mask] = (*colour, 1.0)
        ax.imshow(rgba, extent=(-rng, rng, -rng, rng), origin="upper", zorder=0, interpolation="nearest")
        proxies.append(Patch(facecolor=colour, edgecolor="none", label=f"seg: {cls.replace('_', ' ')}"))
    return proxies


def _draw_map(ax, run: Run, token: str) -> None:
    rec = jsonl_by_token(run.predictions / "mapping.jsonl").get(token, {})
    seen = set()
    for line in rec.get("polylines", []):
        if line.get("score", 1.0) < MIN_SCORE:
            continue
        name = map_label(line.get("label"))
        pts = to_screen(line["points"])
        ax.plot(pts[:, 0], pts[:, 1], color=MAP_COLOURS.get(name, "gray"), linewidth=1.5, zorder=2,
                linestyle="--" if name == "divider" else "-",
                label=f"map: {name}" if name not in seen else None)
        seen.add(name)


def _draw_boxes(ax, boxes: list[tuple[np.ndarray, str]], gt: bool) -> list[Patch]:
    """Footprints in the ego frame; GT dashed black, predictions filled in class colours. Returns
    legend proxies, one per predicted class drawn (one "predicted boxes" entry would show one colour)."""
    for i, (fp, name) in enumerate(boxes):
        colour = "black" if gt else CLASS_COLOURS.get(name, "gray")
        ax.add_patch(Polygon(to_screen(fp), closed=True, fill=not gt, alpha=0.9 if gt else 0.45,
                             facecolor=colour, edgecolor=colour, linestyle="--" if gt else "-",
                             linewidth=1.0, zorder=4 if gt else 3, label="GT boxes" if gt and i == 0 else None))
        if not gt:  # heading: centre to the middle of the front edge
            front = to_screen([(fp[0] + fp[3]) / 2, fp.mean(axis=0)])
            ax.plot(front[:, 0], front[:, 1], color=colour, linewidth=1, zorder=3)
    if gt:
        return []
    names = sorted({name for _, name in boxes})
    return [Patch(facecolor=CLASS_COLOURS.get(n, "gray"), alpha=0.45, label=f"pred: {n.replace('_', ' ')}")
            for n in names]


def _draw_motion(ax, run: Run, token: str) -> None:
    rec = jsonl_by_token(run.predictions / "motion.jsonl").get(token, {})
    first = True
    for agent in rec.get("agents", []):
        if agent.get("score", 0.0) < MIN_SCORE:
            continue
        trajs = np.asarray(agent["trajectories"], dtype=float)      # (6, 12, 2) ego-frame positions
        best = int(np.argmax(agent.get("mode_scores", [1.0] * len(trajs))))
        centre = np.asarray(agent["center"], dtype=float)[None]
        for m, traj in enumerate(trajs):
            pts = to_screen(np.concatenate([centre, traj]))
            ax.plot(pts[:, 0], pts[:, 1], color="darkorange", linewidth=1.8 if m == best else 0.6,
                    alpha=0.95 if m == best else 0.35, zorder=5,
                    label="agent motion (best mode bold)" if first and m == best else None)
        first = False


def _draw_ego(ax, run: Run, token: str) -> None:
    ax.add_patch(Polygon(to_screen(box_footprint((0.0, 0.0), EGO_WL, 0.0)), closed=True, facecolor="black",
                         edgecolor="black", zorder=6, label="ego"))
    rec = jsonl_by_token(run.predictions / "planning.jsonl").get(token)
    if not rec:
        return
    chosen = command_name(rec.get("command"))
    for name, plan in plans_by_command(rec).items():
        pts = to_screen(np.concatenate([np.zeros((1, 2)), plan]))
        ax.plot(pts[:, 0], pts[:, 1], color=PLAN_COLOURS.get(name, "k"), linewidth=3 if name == chosen else 1.5,
                marker="o", markersize=3, zorder=7,
                label=f"ego plan: {name.replace('_', ' ')}" + (" (command)" if name == chosen else ""))


def draw_bev(run: Run, token: str, view: SampleView | None, path: Path) -> Path:
    """One BEV panel of `token` from `run`'s predictions (and GT from `view` when given)."""
    fig, ax = plt.subplots(figsize=(6.4, 6.4))
    proxies = _draw_segmentation(ax, run, token)
    _draw_map(ax, run, token)
    if view is not None:
        boxes = submission_boxes(submission_results(run.predictions / "detection.json").get(token, []), MIN_SCORE)
        proxies = _draw_boxes(ax, _ego_boxes(boxes, view.ego_to_global), gt=False) + proxies
        _draw_boxes(ax, _ego_boxes(view.gt, view.ego_to_global), gt=True)
    _draw_motion(ax, run, token)
    _draw_ego(ax, run, token)
    ax.set_xlim(-VIEW, VIEW)
    ax.set_ylim(-VIEW, VIEW)
    ax.set_aspect("equal")
    ax.set_xlabel("← left   lateral (m)   right →")
    ax.set_ylabel("longitudinal (m), forward ↑")
    ax.set_title(f"{run.label}: sample {token[:12]}", fontsize=10)
    handles, _ = ax.get_legend_handles_labels()
    ax.legend(handles=handles + proxies, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    ax.grid(alpha=0.2)
    return save(fig, path)


def bev_runs(runset: RunSet) -> list[Run]:
    """Up to MAX_RUNS runs with predictions: the clean run of each grid (the model a robustness study
    is about; in `rctad demo` the shipped model), then the runs given directly."""
    runs = [g.clean for g in runset.grids if g.clean is not None and g.clean.predictions.is_dir()]
    runs += [r for r in runset.runs if not r.missing and r.predictions.is_dir()]
    return runs[:MAX_RUNS]


def bev_figures(runset: RunSet, fig_dir: Path) -> tuple[list[Figure], list[str]]:
    """A Fig. 6-style BEV panel for up to two runs (`bev_runs`)."""
    figures, notes = [], []
    runs = bev_runs(runset)
    if not runs:
        return [], ["no run with a predictions/ folder: no BEV figure"]
    for run in runs:
        token = pick_sample(run)
        if token is None:
            notes.append(f"run '{run.label}' has no planning.jsonl or detection.json samples: no BEV figure")
            continue
        view = sample_view(run, token)
        if view is None:
            notes.append(f"run '{run.label}': dataroot '{run.dataroot}' unreadable, so boxes (global frame) and GT "
                         "are not drawn in the BEV figure; map, motion and plans are")
        path = draw_bev(run, token, view, fig_dir / f"bev_{slug(run.label)}.png")
        gt = f" {len(view.gt)} GT boxes dashed black;" if view is not None and view.gt else ""
        n_det = len(submission_boxes(submission_results(run.predictions / "detection.json").get(token, []), MIN_SCORE))
        dets = f"filled boxes: the {n_det} detections with score ≥ {MIN_SCORE};" if view is not None else ""
        figures.append((f"BEV view: {run.label}", path,
                        f"Sample {token}, ego frame (forward up). Shaded: predicted BEV segmentation; lines: "
                        f"predicted vector map (score ≥ {MIN_SCORE}); {dets}{gt} orange: agent futures (6 modes, "
                        "best bold); ego plans for the three commands, the given command bold."))
    return figures, notes

