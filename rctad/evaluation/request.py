"""What `rctad eval` is asked to do, and the checkpoint it is asked about, checked without torch: a
refused request (a checkpoint that does not exist, a bad --corrupt or --severity) costs no import of the
model (rctad/evaluation/runner.py runs it; rctad/evaluation/grid_spec.py parses a grid's conditions)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rctad.corruptions.nuscenes_c import NuScenesCLevel
    from rctad.corruptions.schedule import Schedule


@dataclass
class EvalRequest:
    checkpoint: Path
    out: Path
    dataroot: str | None = None
    version: str | None = None
    split: str | None = None
    overrides: dict[str, Any] = field(default_factory=dict)  # inference-time switches, e.g. {"rca.tau": 0.75}
    corruption: Schedule | NuScenesCLevel | None = None   # images corrupted on the fly (its record goes to metrics.json)
    seed: int = 0
    device: str = "auto"
    batch_size: int = 1
    name: str | None = None
    planning_protocol: str = "vad"                        # "vad" (averaged, default) or "uniad" (at t)
    protocols: tuple = ("vad",)                           # rctad.evaluation.protocols names, side by side
    images_from: Path | None = None                       # a nuScenes-C level folder read instead of the dataroot's images
    overwrite: bool = False                               # replace an existing run at `out` as a whole (rctad/utils/rundir.py)
    planning_probe: bool = False                          # plan again blind and without ego status (rctad/evaluation/planning_probe.py)
    subset: str | None = None                             # planning also on a frame subset (rctad.evaluation.subsets)


def check_probe_arg(planning_probe: bool, corrupt, images_from) -> None:
    """--planning-probe plans clean frames again blind: refused with a corruption or nuScenes-C images."""
    from rctad.errors import UserError
    if planning_probe and (corrupt is not None or images_from is not None):
        raise UserError("--planning-probe compares the clean plans with blind ones; run it without --corrupt "
                        "and --images-from")


def check_checkpoint_arg(checkpoint: str | None, announce=print) -> Path:
    """`--checkpoint` as typed (a path, a shipped model's name, or nothing: rctad/zoo.py
    `resolve_checkpoint`) -> the checkpoint's path, refused now (before torch loads) where no file is
    there; `announce` gets one line saying which and why."""
    from rctad.utils.io import check_checkpoint_file
    from rctad.zoo import resolve_checkpoint
    resolved = resolve_checkpoint(checkpoint)
    if announce is not None:
        announce(resolved.why)
    return check_checkpoint_file(resolved.path)
