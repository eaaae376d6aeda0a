"""A corruption grid: the clean run plus one run per (corruption type, severity), then robustness.

Layout (docs/interfaces.md §4): `<out>/clean/`, `<out>/<type>-s<severity>/`, `grid.json` (the
conditions and their run directories) and `robustness.json` (RR, mRR, CE, mCE per metric and the
AUROC of 1 - R_t per corruption). A family or `all` expands to its member types (one condition each).

RoboBEV's nuScenes-C types (`Fog`, ..., `nuscenes-c` for all 8) run at levels easy / mid / hard in
their loader form (`corruptions.nuscenes_c.NuScenesCLevel`, applied by `rctad.data.stored_corrupt`),
in `<out>/<Type>-<level>/` as an `--images-from` grid names them; robustness.json then also holds
`published_baseline` (mCE / mRR against RoboBEV's published DETR3D row, `evaluation.nuscenes_c`).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Union

from rctad.errors import UserError
from rctad.evaluation.results import RunMetrics
from rctad.evaluation.runner import EvalRequest, evaluate_later
from rctad.utils.io import atomic_write_json
from rctad.utils.rundir import run_directory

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


def evaluate_grid(base: EvalRequest, spec: GridSpec, *, include_clean: bool = True, on_condition=None) -> dict:
    """Run every condition of the grid into `base.out` and write grid.json and robustness.json (rank 0
    writes them; under torchrun every rank returns the same summary)."""
    from rctad.data.nusc import shared_tables
    from rctad.runtime.encoder_cache import shared_encoder_outputs
    from rctad.runtime.distributed import session

    # clean frames recur in every condition; the nuScenes tables are read once for all of them
    with session(base.device) as info, shared_encoder_outputs(), shared_tables():
        return _evaluate_grid(base, spec, include_clean, on_condition, info.is_main)


def _evaluate_grid(base: EvalRequest, spec: GridSpec, include_clean: bool, on_condition, is_main: bool) -> dict:
    from rctad.evaluation.runner import check_request
    out = Path(base.out)
    runs: dict[str, dict] = {}
    # every schedule, the baseline and the request are checked before the first condition runs
    todo = ([("clean", None)] if include_clean else []) + [(condition_tag(n, s), spec.schedule(n, s, base.seed))
                                                           for n, s in spec.conditions()]
    if spec.baseline:
        _load_baseline(spec.baseline)
    check_request(base)
    with run_directory(out, base.overwrite, enabled=is_main) as staged:   # the grid is one unit
        for tag, schedule in todo:   # in an overlapped_scoring() block, scoring runs beside the next condition
            if on_condition is not None and is_main:
                on_condition(tag)
            req = dataclasses.replace(base, out=staged / tag, name=f"{base.name or out.name}/{tag}", corruption=schedule)
            runs[tag] = {"dir": tag, "metrics": evaluate_later(req), "corruption": None if schedule is None else schedule.record()}
        for run in runs.values():
            run["metrics"] = run["metrics"].result()
        grid = {"spec": dataclasses.asdict(spec), "conditions": {t: {"dir": r["dir"], "corruption": r["corruption"]} for t, r in runs.items()}}
        robustness = summarise(runs, spec.baseline)
        if any(isinstance(s, str) for _, s in spec.conditions()):   # nuScenes-C levels: mCE against DETR3D
            from rctad.evaluation.nuscenes_c import against_published
            robustness["published_baseline"] = against_published(runs)
        if is_main:
            atomic_write_json(staged / "grid.json", grid)
            atomic_write_json(staged / "robustness.json", robustness)
    return robustness


GRID_METRICS = {"NDS": ("detection", "NDS"), "mAP": ("detection", "mAP"),
                "L2": ("planning", "L2", "avg"), "collision": ("planning", "collision", "avg")}


def _by_corruption(runs: dict[str, dict], path: tuple[str, ...]) -> dict[str, dict[int, float | None]]:
    grid: dict[str, dict[int, float | None]] = {}
    for r in runs.values():
        c = r.get("corruption")
        if c is not None:
            grid.setdefault(c["type"], {})[c["severity"]] = RunMetrics.from_dict(r["metrics"]).value(*path)
    return grid


def summarise(runs: dict[str, dict], baseline_dir: str | None) -> dict:
    """RR / CE per corruption and their means (metrics.md, nuScenes-C) for NDS, mAP, L2, collision,
    plus the AUROC of 1 - R_t per corruption (mean over its severities)."""
    from rctad.evaluation.robustness import robustness_summary
    baseline = _load_baseline(baseline_dir) if baseline_dir else None
    clean = RunMetrics.from_dict(runs.get("clean", {}).get("metrics", {}))
    table = {}
    for name, path in GRID_METRICS.items():
        base_grid = _by_corruption(baseline, path) if baseline else None
        table[name] = (clean.value(*path), _by_corruption(runs, path), base_grid)
    aurocs = {}
    for c, by_sev in _by_corruption(runs, ("reliability", "auroc")).items():
        vals = [v for v in by_sev.values() if v is not None]
        aurocs[c] = sum(vals) / len(vals) if vals else None
    return robustness_summary(table, baseline_dir, aurocs)


def _load_baseline(path: str) -> dict:
    import json
    from rctad.errors import UserError
    grid = Path(path) / "grid.json"
    if not grid.is_file():
        raise UserError(f"--baseline '{path}' is not a corruption-grid directory (no grid.json); run `rctad eval --corrupt ...` for the baseline first")
    conds = json.loads(grid.read_text())["conditions"]
    return {t: {"metrics": json.loads((Path(path) / c["dir"] / "metrics.json").read_text()), "corruption": c["corruption"]}
            for t, c in conds.items()}
