"""The six cameras of one sample with the predicted boxes projected (rctad.geometry), and the
corruption contact sheet drawn by `rctad.corruptions.sheet.contact_sheet` when that module exists."""
from __future__ import annotations

import importlib
from pathlib import Path

import cv2
import matplotlib.pyplot as plt
from matplotlib.lines import Line2D
import numpy as np

from rctad.geometry import apply_transform, box_corners, invert_transform, project_to_image
from rctad.reports.dataroot import Box, Camera, submission_boxes
from rctad.reports.fig_bev import CLASS_COLOURS, MIN_SCORE, bev_runs, pick_sample, sample_view
from rctad.reports.figure_files import Figure, save, slug
from rctad.reports.predictions import submission_results
from rctad.reports.runs import RunSet
from rctad.utils.io import atomic_path

LAYOUT = (("CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT"), ("CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT"))
EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7))


def read_rgb(path: Path) -> np.ndarray | None:
    """A JPEG as (H, W, 3) uint8 RGB, or None when unreadable."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    return None if img is None else cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def project_box(box: Box, cam: Camera, hw: tuple[int, int]) -> np.ndarray | None:
    """The 8 corners (8, 2) of a global box in `cam`'s pixels; None if any corner is behind the camera
    or the box falls outside the image."""
    corners = box_corners(box.center, box.wlh, box.yaw)                              # (8, 3) global
    ego = apply_transform(invert_transform(cam.ego_to_global), corners)              # (8, 3) camera-time ego
    uv, depth = project_to_image(ego, cam.cam_to_ego, cam.intrinsic)                 # (8, 2), (8,)
    if np.any(depth < 0.5):
        return None
    h, w = hw
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    return uv if inside.any() else None


def draw_cameras(images: dict[str, np.ndarray], cams: dict[str, Camera], boxes: list[Box], title: str,
                 path: Path, gt: list[Box] = ()) -> Path:
    """2 x 3 camera panels (front row, back row as nuScenes shows them); predicted boxes in class
    colours, GT boxes thin dashed white."""
    h0, w0 = next(iter(images.values())).shape[:2]
    # constrained layout leaves room for each panel's title (with tight_layout the back row's titles
    # ran into the front row's images)
    fig, axes = plt.subplots(2, 3, figsize=(12, 12 * 2 * h0 / (3 * w0) + 1.0), layout="constrained")
    for row, names in zip(axes, LAYOUT):
        for ax, name in zip(row, names):
            ax.axis("off")
            ax.set_title(name, fontsize=8)
            if name not in images:
                ax.text(0.5, 0.5, "no image", ha="center", va="center", transform=ax.transAxes)
                continue
            img = images[name]
            ax.imshow(img)
            for box, is_gt in [(b, True) for b in gt] + [(b, False) for b in boxes]:
                uv = project_box(box, cams[name], img.shape[:2])
                if uv is None:
                    continue
                colour = "white" if is_gt else CLASS_COLOURS.get(box.name, "yellow")
                for a, b in EDGES:
                    ax.plot(uv[[a, b], 0], uv[[a, b], 1], color=colour, linewidth=0.8 if is_gt else 1.5,
                            linestyle="--" if is_gt else "-")
            ax.set_xlim(0, img.shape[1])
            ax.set_ylim(img.shape[0], 0)
    fig.suptitle(title, fontsize=10)
    handles = [Line2D([], [], color="white", linestyle="--", linewidth=0.8, label="GT")] if gt else []
    handles += [Line2D([], [], color=CLASS_COLOURS.get(n, "yellow"), linewidth=1.5, label=n.replace("_", " "))
                for n in sorted({b.name for b in boxes})]
    if handles:  # on a grey strip so that the white GT entry shows
        leg = fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 11), fontsize=8,
                         frameon=True)
        leg.get_frame().set_facecolor("0.55")
    return save(fig, path)


def camera_figures(runset: RunSet, fig_dir: Path) -> tuple[list[Figure], list[str]]:
    """The six cameras of the BEV figure's sample with the predicted boxes; skipped without images."""
    figures, notes = [], []
    for run in bev_runs(runset)[:1]:
        token = pick_sample(run)
        view = sample_view(run, token) if token else None
        if view is None or not view.cameras:
            notes.append(f"run '{run.label}': no readable dataroot images (dataroot '{run.dataroot}', version "
                         f"'{run.version}'): six-camera figure skipped")
            continue
        images = {c: read_rgb(cam.image) for c, cam in view.cameras.items()}
        images = {c: im for c, im in images.items() if im is not None}
        if not images:
            notes.append(f"run '{run.label}': camera images of sample {token} are missing: six-camera figure skipped")
            continue
        boxes = submission_boxes(submission_results(run.predictions / "detection.json").get(token, []), MIN_SCORE)
        path = draw_cameras(images, view.cameras, boxes, f"{run.label}: sample {token[:12]}",
                            fig_dir / f"cameras_{slug(run.label)}.png", gt=view.gt)
        figures.append((f"Six cameras: {run.label}", path,
                        f"Sample {token}: {len(boxes)} predicted boxes with score ≥ {MIN_SCORE} (class colours) and "
                        f"{len(view.gt)} GT boxes (dashed white) projected into each camera (clean images from the "
                        "dataroot; a corrupted run saw them corrupted)."))
    if not figures and not notes:
        notes.append("no run with predictions: six-camera figure skipped")
    return figures, notes


def contact_sheet_figure(runset: RunSet, fig_dir: Path) -> tuple[list[Figure], list[str]]:
    """`rctad.corruptions.sheet.contact_sheet(image_bgr) -> sheet_bgr` on a front-camera image of the
    dataroot, written as it comes (its labels are drawn at full resolution)."""
    try:
        sheet = importlib.import_module("rctad.corruptions.sheet")
        contact_sheet = sheet.contact_sheet
    except (ImportError, AttributeError):
        return [], ["rctad.corruptions.sheet.contact_sheet does not exist: corruption contact sheet skipped"]
    image = _front_image(runset)
    if image is None:
        return [], ["no dataroot image to corrupt: corruption contact sheet skipped"]
    bgr = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    out = contact_sheet(bgr, tile_width=min(240, bgr.shape[1]))
    if not isinstance(out, np.ndarray) or out.ndim != 3:
        return [], [f"contact_sheet returned {type(out).__name__}, not an (H, W, 3) image: skipped"]
    path = save_png(out, fig_dir / "contact_sheet.png")
    return [("Corruption contact sheet", path,
             "Every corruption type (rows) at every severity (columns) on one front-camera image of the dataroot; "
             "the temporal 'stuck' type shows the image unchanged (it needs a previous frame).")], []


def save_png(bgr: np.ndarray, path: Path) -> Path:
    """Write a BGR uint8 image as PNG atomically (temp file in the same folder, then rename)."""
    with atomic_path(path, ".png") as tmp:
        if not cv2.imwrite(str(tmp), bgr):
            raise OSError(f"could not write {tmp}")
    return path


def _front_image(runset: RunSet) -> np.ndarray | None:
    for run in bev_runs(runset):
        token = pick_sample(run)
        view = sample_view(run, token) if token else None
        cam = view.cameras.get("CAM_FRONT") if view else None
        if cam is not None and (img := read_rgb(cam.image)) is not None:
            return img
    return None
