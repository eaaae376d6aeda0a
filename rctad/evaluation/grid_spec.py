"""A corruption grid's conditions, parsed and checked without torch (`rctad eval --corrupt ...
--severity ...`; rctad/evaluation/grid.py runs them): our types at severities 1..5, RoboBEV's
nuScenes-C types at levels easy / mid / hard, a family or `all` expanded to its member types."""
from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Union

from rctad.errors import UserError

if TYPE_CHECKING:
    from rctad.corruptions.nuscenes_c import NuScenesCLevel
    from rctad.corruptions.schedule import Schedule

Level = Union[int, str]   # a condition's level: one of SEVERITIES (our types) or of nuscenes_c.LEVEL_NAMES


@dataclasses.dataclass(frozen=True)
class GridSpec:
    corrupt: str                 # type, family, "all", or a comma-separated list of those (TYPE:S: that severity only)
    severities: tuple[int, ...]  # levels of corruptions.SEVERITIES, validated once (corruptions.request.parse_severities)
    frames: str = "all"          # all | fraction (e.g. 0.3) | bursts:L:M
    cameras: str = "all"         # all | CAM_A,CAM_B | k:N
    baseline: str | None = None  # a grid directory of the named baseline model, for CE / mCE
    levels: tuple[str, ...] = ()  # nuScenes-C types' levels (corruptions.request.parse_levels), instead of severities

    def conditions(self) -> list[tuple[str, Level]]:
        """(type, level) in order; a part `TYPE:S` (e.g. `camera_crash:3`, `Fog:hard`) takes level S
        alone instead of `severities` / `levels`."""
        from rctad.corruptions import nuscenes_c
        from rctad.corruptions.request import parse_levels, parse_severities
        ours = nuscenes_c.types_named(self.corrupt) is None
        out: list[tuple[str, Level]] = []
        for part in self.corrupt.split(","):
            name, _, level = part.strip().partition(":")
            if ours:
                names, levels = _resolve(name.strip()), parse_severities(level) if level else self.severities
            else:
                names, levels = nuscenes_c.types_named(name), parse_levels(level) if level else self.levels
                if not levels:
                    raise UserError(f"{name.strip()} is a nuScenes-C type: give its levels, --severity easy|mid|hard|all")
            out += [(n, s) for n in names for s in levels if (n, s) not in out]
        return out

    def schedule(self, name: str, severity: Level, seed: int) -> "Schedule | NuScenesCLevel":
        """The schedule of one condition: `severity` is one of `conditions()`' levels, taken as it is;
        a nuScenes-C level has RoboBEV's fixed frame / camera rules, so frames and cameras stay 'all'."""
        from rctad.corruptions.nuscenes_c import NuScenesCLevel
        from rctad.corruptions.schedule import Schedule, SeverityRule
        if isinstance(severity, str):
            if (self.frames, self.cameras) != ("all", "all"):
                raise UserError("nuScenes-C types have RoboBEV's fixed frame and camera rules; drop --frames / "
                                "--cameras, or evaluate one of our types (e.g. camera_crash) with a schedule")
            return NuScenesCLevel(name, severity, seed)
        return Schedule.parse(type=name, severity=SeverityRule(severity), frames=self.frames, cameras=self.cameras,
                              seed=seed)


def _resolve(name: str) -> list[str]:
    """Our types meant by `name` (`corruptions.resolve`); an unknown name's error lists nuScenes-C's too."""
    from rctad.corruptions import nuscenes_c, resolve
    try:
        return resolve(name)
    except UserError as err:
        raise UserError(f"{err}; nuScenes-C types (levels easy / mid / hard): {', '.join(nuscenes_c.FOLDERS)} "
                        f"or '{nuscenes_c.ALL_NAME}'") from None


def condition_tag(name: str, severity: Level) -> str:
    """A condition's run folder: `<type>-s<severity>` (ours), `<Type>-<level>` (nuScenes-C, as `--images-from`)."""
    return f"{name}-{severity}" if isinstance(severity, str) else f"{name}-s{severity}"


def grid_spec(corrupt: str, severity: str | None, frames: str = "all", cameras: str = "all",
              baseline: str | None = None) -> GridSpec:
    """`rctad eval --corrupt ... --severity ...` as a GridSpec, the severity parsed once: 1..5 / a list /
    all for our types (default 3), easy / mid / hard / a list / all for nuScenes-C types (default mid)."""
    from rctad.corruptions import nuscenes_c
    from rctad.corruptions.request import parse_levels, parse_severities
    if nuscenes_c.types_named(corrupt) is None:
        spec = GridSpec(corrupt, parse_severities(severity or "3"), frames, cameras, baseline)
    else:
        spec = GridSpec(corrupt, (), frames, cameras, baseline, levels=parse_levels(severity or "mid"))
    spec.schedule(*spec.conditions()[0], 0)   # names, levels, frames and cameras checked now
    return spec
