"""`rctad corrupt export`: a corrupted copy of a split's camera key frames in nuScenes-C's layout.

A request names the dataroot (real nuScenes or `rctad synth` output: the same code path, the
devkit's tables say which files are camera key frames), a type and a severity:

- one of RoboBEV's 8 nuScenes-C types by its folder name (CameraCrash, FrameLost, MotionBlur,
  ColorQuant, Brightness, LowLight, Fog, Snow; `nuscenes-c` for all 8, or a comma list) with
  severity easy | mid | hard | all, at RoboBEV's parameters and camera / frame rules
  (`rctad.corruptions.nuscenes_c`); frames and cameras must stay `all` (those rules are fixed);
- or one of our types or families (`rctad corrupt --list`) with severity 1..5, `ramp:A:B` or
  `all`, and our frame / camera schedules, into `<type>/<severity>/`.

Every folder is written by `rctad.corruptions.export.export_level` (atomic, resumable, manifest).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

from rctad.corruptions.nuscenes_c import ALL_NAME as NUSCENES_C_ALL
from rctad.errors import UserError


@dataclass(frozen=True)
class ExportRequest:
    dataroot: Optional[str]     # None: the embedded synthetic set (written first if absent)
    version: Optional[str]      # None: v1.0-mini
    split: Optional[str]        # None: mini_val
    out: str
    type: str
    severity: str = "all"
    frames: str = "all"
    cameras: str = "all"
    seed: int = 0


def targets(req: ExportRequest) -> list:
    """The (type, severity) folders a request writes, each as a delivery target."""
    from rctad.corruptions import SEVERITIES, nuscenes_c
    from rctad.corruptions.delivery import NuScenesCTarget, ScheduleTarget
    from rctad.corruptions.schedule import Schedule

    if isinstance(req.seed, bool) or not isinstance(req.seed, int) or req.seed < 0:
        raise UserError(f"--seed must be a non-negative integer, got {req.seed!r}")
    parts = [p.strip() for p in str(req.type).split(",") if p.strip()]
    folders = [f for p in parts for f in (nuscenes_c.FOLDERS if p == NUSCENES_C_ALL else [p])]
    if folders and all(f in nuscenes_c.LEVELS for f in folders):
        if (req.frames, req.cameras) != ("all", "all"):
            raise UserError("nuScenes-C types have RoboBEV's fixed frame and camera rules; drop --frames / "
                            "--cameras, or export one of our types (e.g. camera_crash) with a schedule")
        levels = nuscenes_c.LEVEL_NAMES if req.severity == "all" else [req.severity]
        for level in levels:
            nuscenes_c.level_index(level)
        return [NuScenesCTarget(f, level, req.seed) for f in folders for level in levels]
    if any(f in nuscenes_c.LEVELS for f in folders):
        raise UserError("do not mix nuScenes-C types (CamelCase) with our types in one --type")
    severities = [str(s) for s in SEVERITIES] if req.severity == "all" else [req.severity]
    try:
        return [ScheduleTarget(Schedule.parse(type=req.type, severity=s, frames=req.frames, cameras=req.cameras,
                                              seed=req.seed)) for s in severities]
    except UserError as err:
        if "unknown corruption" in str(err):
            raise UserError(f"{err}; nuScenes-C types: {', '.join(nuscenes_c.FOLDERS)} or '{NUSCENES_C_ALL}'") from None
        raise


def check_out(dataroot: Path, out: Path) -> None:
    """Refuse an output folder that is the dataroot or inside it."""
    root, target = Path(dataroot).resolve(), Path(out).expanduser().resolve()
    if target == root or root in target.parents:
        raise UserError(f"--out '{out}' is inside the dataroot '{dataroot}'; write the export to a folder outside it")


def check_source_args(req: ExportRequest, embedded_version: str) -> None:
    """Empty --dataroot / --version / --split refused, and a --version the embedded set cannot provide
    (it is one version; another needs the --dataroot that holds it)."""
    for flag, value in (("--dataroot", req.dataroot), ("--version", req.version), ("--split", req.split)):
        if value is not None and not str(value).strip():
            raise UserError(f"{flag} is empty; pass a value or leave the option out for the default")
    if not req.dataroot and req.version is not None and req.version != embedded_version:
        raise UserError(f"--version {req.version}: the embedded synthetic set is {embedded_version}; pass "
                        f"--dataroot of a set of that version, or drop --version")


def _source(req: ExportRequest) -> tuple[Path, str, str]:
    from rctad.config import Config
    version, split = req.version or "v1.0-mini", req.split or "mini_val"
    if req.dataroot:
        return Path(req.dataroot).expanduser(), version, split
    from rctad.pipeline import ensure_dataroot
    cfg, root = ensure_dataroot(Config(), announce=True)   # the embedded set
    return root, cfg.data.version, req.split or cfg.data.val_split


def run_export(req: ExportRequest, *, on_start: Optional[Callable[[int], None]] = None,
               progress: Optional[Callable[[int], None]] = None) -> list[Path]:
    """Write every folder of the request; `on_start(total images)` once, `progress(n)` as images finish."""
    from rctad.corruptions.export import export_level
    from rctad.data.keyframes import camera_keyframes
    from rctad.data.nusc import check_dataroot

    from rctad.utils.io import check_writable_dir
    from rctad.utils.rundir import exclusive_writer

    from rctad.config import Config

    if not str(req.out).strip():
        raise UserError("--out is empty; pass the folder to export into")
    out = Path(req.out).expanduser()
    todo = targets(req)
    check_source_args(req, Config().data.version)
    check_writable_dir(out, "--out")   # a read-only or file --out: before the embedded set is written
    with exclusive_writer(out):
        root, version, split = _source(req)
        root = check_dataroot(root, version)
        check_out(root, out)
        scenes = camera_keyframes(root, version, split)
        if on_start is not None:
            on_start(len(todo) * sum(6 * len(s.frames) for s in scenes))
        base = {"dataroot": str(root.resolve()), "version": version, "split": split}
        return [export_level(t, scenes, root, out, {**base, **t.describe()}, progress) for t in todo]
