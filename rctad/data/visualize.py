"""A picture of one sample: the six cameras with projected GT boxes, and a BEV panel.

Cameras are laid out as the car sees them (front row FRONT_LEFT, FRONT, FRONT_RIGHT; back row
BACK_LEFT, BACK, BACK_RIGHT), decoded through the same `ImageTransform` as the network input so
the drawn boxes also check the intrinsics adjustment. The BEV panel shows forward up and left on
the left: the record's semantic masks (drawn with `geometry.bev_to_image`), the vector map
polylines, box footprints with their velocities, the ego box, its GT future and the command.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from rctad.config import CAMERAS, COMMANDS, DETECTION_CLASSES, MAP_CLASSES, SEG_CLASSES
from rctad.data.images import ImageTransform, read_jpeg
from rctad.data.records import SampleRecord
from rctad.geometry import BevGrid, bev_to_image, box_corners, box_footprint, project_to_image
from rctad.utils.io import atomic_path

LAYOUT = (("CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT"), ("CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT"))
CLASS_RGB = np.array([(255, 158, 0), (255, 99, 71), (233, 150, 70), (255, 69, 0), (255, 140, 0), (112, 128, 144),
                      (255, 61, 99), (220, 20, 60), (0, 0, 230), (47, 79, 79)], dtype=np.uint8)  # DETECTION_CLASSES
SEG_RGB = {"drivable_area": (200, 200, 200), "ped_crossing": (250, 180, 180), "walkway": (170, 220, 170),
           "divider": (120, 90, 200), "vehicle": (60, 120, 255), "pedestrian": (230, 40, 40)}
MAP_COLORS = {"ped_crossing": "#d62728", "divider": "#ff7f0e", "boundary": "#2ca02c"}
_EDGES = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)]
EGO_WL = (1.85, 4.084)


def camera_panel(rec: SampleRecord, dataroot: Path, cam: int, width: int) -> np.ndarray:
    """(h, width, 3) RGB image of one camera with the record's boxes drawn (front face marked)."""
    h0, w0 = rec.image_hw
    tf = ImageTransform((h0, w0), (int(round(h0 * width / w0)), width))
    img = tf.apply(read_jpeg(Path(dataroot) / rec.cam_paths[cam], tf.reduction))[..., ::-1].copy()
    k = tf.intrinsics(rec.intrinsics[cam])
    for i in range(len(rec.boxes)):
        corners = box_corners(rec.boxes.center[i], rec.boxes.wlh[i], rec.boxes.yaw[i])   # (8, 3)
        uv, depth = project_to_image(corners, rec.cam_to_ego[cam], k)
        if (depth < 0.5).any():
            continue
        if uv[:, 0].max() < 0 or uv[:, 0].min() > img.shape[1] or uv[:, 1].max() < 0 or uv[:, 1].min() > img.shape[0]:
            continue
        color = tuple(int(c) for c in CLASS_RGB[rec.boxes.label[i]])
        pts = np.round(uv).astype(int)
        for a, b in _EDGES:
            thick = 2 if (a, b) in ((0, 1), (4, 5), (0, 4), (1, 5)) else 1  # front face thicker
            cv2.line(img, tuple(pts[a]), tuple(pts[b]), color, thick, cv2.LINE_AA)
    return img


def bev_image(rec: SampleRecord) -> np.ndarray:
    """(H, W, 3) RGB display image of the semantic masks (forward up, left on the left)."""
    seg = np.asarray(rec.seg, dtype=bool)
    out = np.full((*seg.shape[1:], 3), 255, dtype=np.uint8)
    for c, name in enumerate(SEG_CLASSES):
        out[seg[c]] = SEG_RGB[name]
    return bev_to_image(out).copy()


def _event_text(event: dict) -> str:
    if not event.get("cause_instance_token"):
        return event["event"]
    return f"{event['event']} (cause {event['cause_category']}, {event['distance_m']} m, thick box)"


def _draw_bev(ax, rec: SampleRecord, grid: BevGrid, cause: str = "") -> None:
    r = grid.range

    def plot_xy(xy):  # ego (x fwd, y left) -> plot (right, up)
        xy = np.asarray(xy)
        return -xy[..., 1], xy[..., 0]

    ax.imshow(bev_image(rec), extent=(-r, r, -r, r), origin="upper", interpolation="nearest")
    for cls in MAP_CLASSES:
        for line in rec.polylines.get(cls, []):
            ax.plot(*plot_xy(line), color=MAP_COLORS[cls], lw=1.2)
    for i in range(len(rec.boxes)):
        fp = box_footprint(rec.boxes.center[i, :2], rec.boxes.wlh[i, :2], rec.boxes.yaw[i])
        fp = np.vstack([fp, fp[:1]])
        thick = bool(cause) and rec.boxes.instance[i] == cause
        ax.plot(*plot_xy(fp), color=CLASS_RGB[rec.boxes.label[i]] / 255.0, lw=3.0 if thick else 1.0)
        v = rec.boxes.velocity[i]
        if np.isfinite(v).all() and np.hypot(*v) > 0.2:
            (x0, y0), (x1, y1) = [plot_xy(p) for p in (rec.boxes.center[i, :2], rec.boxes.center[i, :2] + v)]
            ax.annotate("", xy=(x1, y1), xytext=(x0, y0), arrowprops=dict(arrowstyle="->", lw=0.8))
    ego = np.vstack([box_footprint((0.0, 0.0), EGO_WL, 0.0)] * 1)
    ax.fill(*plot_xy(ego), color="black")
    fut = rec.ego_future[rec.ego_future_mask]
    if len(fut):
        ax.plot(*plot_xy(np.vstack([[0, 0], fut])), "m.-", lw=1.5, label="ego future (GT)")
    hist = rec.ego_history[rec.ego_history_mask]
    if len(hist):
        ax.plot(*plot_xy(np.vstack([hist, [0, 0]])), "c.--", lw=1.0, label="ego history")
    ax.set_xlim(-r, r)
    ax.set_ylim(-r, r)
    ax.set_title(f"BEV (forward up): command {COMMANDS[rec.command]}", fontsize=9)
    ax.legend(loc="lower left", fontsize=6)
    ax.set_xlabel("-y (m)", fontsize=7)
    ax.set_ylabel("x (m)", fontsize=7)


def render_sample(rec: SampleRecord, dataroot: str | Path, out_png: str | Path, *, grid: BevGrid | None = None,
                  width: int = 480, event: dict | None = None) -> Path:
    """Write the picture of `rec` to `out_png` (atomically) and return its path. `event`: the frame's row
    of the synthetic set's event table (rctad/synth/event_table.py), named in the title; its cause's box
    is drawn thick in the BEV."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    grid = grid or BevGrid(51.2, tuple(rec.seg.shape[1:]) if rec.seg is not None else (50, 50))
    fig = Figure(figsize=(18, 6.5), dpi=100)
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(2, 4, width_ratios=[1, 1, 1, 1.15], wspace=0.05, hspace=0.12)
    for row, names in enumerate(LAYOUT):
        for col, name in enumerate(names):
            ax = fig.add_subplot(gs[row, col])
            ax.imshow(camera_panel(rec, Path(dataroot), CAMERAS.index(name), width))
            ax.set_title(name, fontsize=8)
            ax.axis("off")
    ax = fig.add_subplot(gs[:, 3])
    if rec.seg is not None:
        _draw_bev(ax, rec, grid, cause=(event or {}).get("cause_instance_token", ""))
    handles = [Patch(color=np.array(SEG_RGB[n]) / 255, label=n) for n in SEG_CLASSES]
    handles += [Patch(color=CLASS_RGB[i] / 255, label=n) for i, n in enumerate(DETECTION_CLASSES)]
    fig.legend(handles=handles, loc="lower center", ncol=8, fontsize=7, frameon=False)
    fig.suptitle(f"{rec.scene_name} #{rec.index_in_scene}  sample {rec.token}  ({rec.location}, {len(rec.boxes)} boxes)"
                 + (f"  event: {_event_text(event)}" if event else ""), fontsize=10)
    out = Path(out_png)
    with atomic_path(out, ".png") as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")
    return out


def find_record(records: list[SampleRecord], sample: str) -> SampleRecord:
    """A record by index in the split (an integer string) or by sample token."""
    from rctad.errors import UserError
    if sample.lstrip("-").isdigit():
        i = int(sample)
        if not 0 <= i < len(records):
            raise UserError(f"sample index {i} is outside the split's {len(records)} samples; pass 0..{len(records) - 1} "
                            f"or a sample token")
        return records[i]
    for r in records:
        if r.token == sample:
            return r
    raise UserError(f"sample token '{sample}' is not in this split; pass an index 0..{len(records) - 1} or a token of it")
