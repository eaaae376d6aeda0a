"""Read run directories (docs/interfaces.md sections 3-4) into plain records; nothing here computes a metric.

Three kinds of directory are recognised by the file they hold:
- a run: `metrics.json` (+ `config.toml`, `predictions/`, `reliability.csv`);
- a corruption grid: `grid.json` + `robustness.json` and one run directory per condition;
- an ablation: `ablation.json` and one run (or grid) directory per variant.
A directory holding none of these but sub-directories that do is read as a collection of them.
A path that is missing or unreadable becomes a `Run` with `missing=True` (its table rows show "-")
and a note; nothing here raises on a bad run.
"""
from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rctad.config import RCAConfig
from rctad.errors import UserError
from rctad.evaluation import tasks
from rctad.evaluation.results import dig
from rctad.reports.training import TrainingRun, is_training_run, read_training_run

DEFAULT_RCA = RCAConfig()   # the paper's tau and alphas: what Tables VII-IX call the default


@dataclass
class Run:
    """One run directory: its metrics.json and config.toml as parsed dicts."""

    path: Path
    metrics: dict = field(default_factory=dict)
    config: dict = field(default_factory=dict)
    missing: bool = False
    group: str | None = None        # name of the grid or ablation that holds it
    ablation: dict = field(default_factory=dict)  # this variant's entry of ablation.json, if any

    @property
    def name(self) -> str:
        """run.name; an ablation variant is named `<ablation>/<variant dir>` (what `rctad ablate` writes,
        and right too for a variant whose run was reused from another directory)."""
        if self.ablation and self.group:
            return f"{self.group}/{self.path.name}"
        return dig(self.metrics, "run", "name") or self.path.name

    @property
    def info(self) -> dict:
        return self.metrics.get("run") or {}

    @property
    def corruption(self) -> dict | None:
        return self.info.get("corruption")

    @property
    def is_clean(self) -> bool:
        return not self.missing and not self.corruption

    @property
    def label(self) -> str:
        """Row label: the run name, with its corruption when it has one."""
        c = self.corruption
        return f"{self.name} [{c.get('type')} s{c.get('severity')}]" if c else self.name

    @property
    def backbone(self) -> str | None:
        if self.info.get("backbone"):
            return str(self.info["backbone"])
        depth = dig(self.config, "model", "backbone_depth")
        if depth is None and self.info.get("preset"):
            from rctad.config import build_config  # the preset's default, when config.toml is absent
            try:
                depth = build_config(self.info["preset"]).model.backbone_depth
            except Exception:  # an unknown preset name: leave the backbone unknown
                depth = None
        return f"R{depth}" if depth is not None else None

    @property
    def input_size(self) -> str | None:
        hw = self.info.get("input_hw") or dig(self.config, "data", "image_hw")
        return f"{hw[0]} × {hw[1]}" if hw else None

    def variant(self, key: str, config_path: tuple[str, str] | None = None) -> Any:
        """A variant switch from metrics.run.variant, else config.toml, else the ablation.json overrides."""
        value = dig(self.info, "variant", key)
        if value is None and config_path is not None:
            value = dig(self.config, *config_path)
            if value is None:
                value = dig(self.ablation, "overrides", ".".join(config_path))
        return value

    @property
    def rca(self) -> bool | None:
        return self.variant("rca", ("rca", "enabled"))

    @property
    def filo(self) -> bool | None:
        """FILO (Eq. 5) lives inside RCA: off whenever RCA is off, whatever rca.filo says."""
        if self.rca is False:
            return False
        return self.variant("filo", ("rca", "filo"))

    @property
    def tau(self) -> float | None:
        return self.variant("tau", ("rca", "tau"))

    @property
    def alphas(self) -> tuple[float, ...] | None:
        a = self.variant("alphas", ("rca", "alphas"))
        return tuple(float(x) for x in a) if a is not None else None

    @property
    def planner(self) -> bool | None:
        return self.variant("planner", ("planner", "enabled"))

    @property
    def det_seg_head(self) -> bool | None:
        """variant.det_seg_head; without it, True where the run has detection or segmentation metrics."""
        value = self.variant("det_seg_head", ("model", "det_seg_head"))
        if value is None and not self.missing:
            value = True if (self.metrics.get("detection") or self.metrics.get("segmentation")) else None
        return value

    @property
    def dataroot(self) -> str | None:
        return self.info.get("dataroot") or dig(self.config, "data", "dataroot") or None

    @property
    def version(self) -> str | None:
        return self.info.get("version") or dig(self.config, "data", "version")

    @property
    def split(self) -> str | None:
        """run.split; a `rctad bench` run records none but times frames of its config's val split."""
        if self.info.get("split"):
            return str(self.info["split"])
        return dig(self.config, "data", "val_split") if self.is_bench else None

    @property
    def is_bench(self) -> bool:
        """A `rctad bench` directory: runtime numbers and no task metrics."""
        return bool(self.metrics.get("runtime")) and not any(self.metrics.get(s) for s in tasks.names())

    @property
    def predictions(self) -> Path:
        return self.path / "predictions"


@dataclass
class Grid:
    """A corruption grid: one run per condition plus grid.json and robustness.json."""

    path: Path
    spec: dict
    robustness: dict | None
    runs: list[Run]
    group: str | None = None

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def rca(self) -> bool | None:
        flags = {r.rca for r in self.runs if not r.missing}
        return flags.pop() if len(flags) == 1 else None

    @property
    def routing_off(self) -> bool:
        """RCA on with tau 0 in every run: Algorithm 1 accepts every frame as it is (rctad demo's second grid)."""
        taus = {r.tau for r in self.runs if not r.missing}
        return self.rca is True and len(taus) == 1 and taus.pop() in (0, 0.0)

    @property
    def label(self) -> str:
        if self.routing_off:
            return "RCA, routing off (τ = 0)"
        return {True: "RCA", False: "no RCA"}.get(self.rca, self.name)

    @property
    def clean(self) -> Run | None:
        return next((r for r in self.runs if r.is_clean), None)


@dataclass
class RunSet:
    """Everything `rctad report` was given, read once."""

    runs: list[Run] = field(default_factory=list)          # top-level runs (Tables I-V, X)
    ablation_runs: list[Run] = field(default_factory=list)  # variants of ablation dirs (Tables VI-IX)
    grids: list[Grid] = field(default_factory=list)
    ablations: list[Path] = field(default_factory=list)
    trainings: list[TrainingRun] = field(default_factory=list)   # `rctad train` directories (loss curves)
    notes: list[str] = field(default_factory=list)

    @property
    def all_runs(self) -> list[Run]:
        return self.runs + self.ablation_runs + [r for g in self.grids for r in g.runs]

    @property
    def table_runs(self) -> list[Run]:
        """Rows of Tables I-V and X: the runs given directly, then each grid's clean run."""
        return self.runs + [g.clean for g in self.grids if g.clean is not None]

    @property
    def variant_runs(self) -> list[Run]:
        """Rows of Tables VI-IX: the ablation variants if any ablation was given, else the clean runs."""
        return self.ablation_runs if self.ablation_runs else [r for r in self.table_runs if r.is_clean]


def _read_json(path: Path, notes: list[str]) -> dict | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        notes.append(f"could not read {path}: {err}")
        return None
    if not isinstance(data, dict):
        notes.append(f"{path} is not a JSON object")
        return None
    return data


def read_run(path: Path, notes: list[str], group: str | None = None) -> Run:
    """One run directory; a missing or unreadable metrics.json gives a `missing` run and a note."""
    metrics_path = path / "metrics.json"
    if not metrics_path.is_file():
        notes.append(f"run '{path}' not found (no metrics.json): its rows show '-'")
        return Run(path, missing=True, group=group)
    metrics = _read_json(metrics_path, notes)
    if metrics is None:
        return Run(path, missing=True, group=group)
    config: dict = {}
    if (path / "config.toml").is_file():
        try:
            config = tomllib.loads((path / "config.toml").read_text())
        except (OSError, tomllib.TOMLDecodeError) as err:
            notes.append(f"could not read {path / 'config.toml'}: {err}")
    return Run(path, metrics, config, group=group)


def _children(path: Path) -> list[Path]:
    return sorted(p for p in path.iterdir() if p.is_dir() and _kind(p) is not None)


def _kind(path: Path) -> str | None:
    for name, kind in (("metrics.json", "run"), ("grid.json", "grid"), ("ablation.json", "ablation")):
        if (path / name).is_file():
            return kind
    return "training" if is_training_run(path) else None


def discover_runs(root: Path) -> list[Path]:
    """Every run, corruption grid, ablation and training directory directly under `root`, newest first (by the
    modification time of the file that marks its kind; ties by name)."""
    if not root.is_dir():
        return []
    found = [(p, _kind(p)) for p in root.iterdir() if p.is_dir()]
    marker = {"run": "metrics.json", "grid": "grid.json", "ablation": "ablation.json", "training": "summary.json"}
    dated = [((p / marker[k]).stat().st_mtime, p.name, p) for p, k in found if k is not None]
    return [p for _, _, p in sorted(dated, key=lambda t: (-t[0], t[1]))]


DEFAULT_RUNS_ROOT = Path("runs")


def default_report_runs(root: Path = DEFAULT_RUNS_ROOT) -> list[Path]:
    """What `rctad report` without arguments reports: `discover_runs(runs/)`, refused when empty."""
    found = discover_runs(root)
    if not found:
        raise UserError(f"nothing to report: no run, grid, ablation or training directory under '{root}/'; run `rctad eval` "
                        f"first or name run directories (rctad report RUN...)")
    return found


def read_grid(path: Path, notes: list[str], group: str | None = None) -> Grid:
    spec = _read_json(path / "grid.json", notes) or {}
    robustness = None
    if (path / "robustness.json").is_file():
        robustness = _read_json(path / "robustness.json", notes)
    else:
        notes.append(f"grid '{path.name}' has no robustness.json: RR and AUROC are computed from its runs, CE shows '-'")
    runs = [read_run(p, notes, group=path.name) for p in _children(path) if _kind(p) == "run"]
    conds = spec.get("conditions") or {}
    for tag, cond in (conds.items() if isinstance(conds, dict) else enumerate(conds)):
        where = cond.get("dir") if isinstance(cond, dict) else None
        if where and not (path / str(where) / "metrics.json").is_file():
            notes.append(f"grid '{path.name}': condition '{tag}' has no run in '{where}': its cells show '-'")
    return Grid(path, spec, robustness, runs, group)


def _ablation_entries(path: Path, notes: list[str]) -> dict[str, dict]:
    """ablation.json's variants ({"variant", "table", "how", "overrides", "dir", ...}) by directory name."""
    data = _read_json(path / "ablation.json", notes) or {}
    out = {}
    for entry in data.get("variants") or []:
        if isinstance(entry, dict) and (entry.get("dir") or entry.get("variant")):
            out[str(entry.get("dir") or entry.get("variant"))] = entry
    return out


def load_runs(paths: list[Path]) -> RunSet:
    """Read every path given on the command line into one `RunSet`; a path that is not a readable run,
    grid, ablation or training directory (or a folder of them) is refused (`check_report_path`)."""
    out = RunSet()
    for path in map(Path, paths):
        check_report_path(path)
        _load_into(out, path, top=True)
    return out


def check_report_path(path: Path) -> None:
    """One line for what makes `path` unreportable: missing, a file, a folder with nothing to report,
    or a run whose metrics.json cannot be read as a JSON object. Inside a grid or an ablation a missing
    condition or variant stays a note and '-' cells (the rest of it is still worth reading)."""
    if not path.exists():
        raise UserError(f"'{path}' does not exist; pass run, grid, ablation or training directories")
    if not path.is_dir():
        raise UserError(f"'{path}' is a file; pass the run directory that holds it (e.g. '{path.parent}')")
    if _is_staging(path):
        raise UserError(f"'{path}' is a run still being written or left by a killed writer (a hidden staging "
                        f"folder); report the finished run beside it, or rerun the command that writes it")
    kind = _kind(path)
    if kind is None and not _children(path):
        raise UserError(f"'{path}' holds no run to report (no metrics.json, grid.json, ablation.json or "
                        f"summary.json in it or its subfolders); run `rctad eval` into it first")
    if kind == "run":
        notes: list[str] = []
        metrics = _read_json(path / "metrics.json", notes)
        if metrics is None:
            raise UserError(f"'{path / 'metrics.json'}' is not a readable metrics file ({notes[0]}); "
                            f"re-run `rctad eval` or `rctad score` into '{path}'")
        sections = (*tasks.names(), "runtime")   # the task table's blocks (rctad/evaluation/tasks.py)
        if not any(isinstance(metrics.get(k), dict) for k in sections):
            raise UserError(f"'{path / 'metrics.json'}' holds none of the sections rctad writes "
                            f"({', '.join(sections)}); it is not an rctad run")


def _load_into(out: RunSet, path: Path, top: bool, group: str | None = None) -> None:
    kind = _kind(path) if path.is_dir() else None
    if kind == "run":
        run = read_run(path, out.notes, group)
        (out.runs if group is None else out.ablation_runs).append(run)
    elif kind == "grid":
        out.grids.append(read_grid(path, out.notes, group))
    elif kind == "training":
        out.trainings.append(read_training_run(path))
    elif kind == "ablation":
        out.ablations.append(path)
        entries = _ablation_entries(path, out.notes)
        for child in _children(path):
            before = len(out.ablation_runs)
            _load_into(out, child, top=False, group=path.name)
            for run in out.ablation_runs[before:]:
                run.ablation = entries.get(child.name, {})
        for name in sorted(set(entries) - {c.name for c in _children(path)}):
            out.notes.append(f"ablation '{path.name}': variant '{name}' has no run directory: it is left out")
    elif path.is_dir() and top and _children(path):
        for child in _children(path):
            _load_into(out, child, top=False, group=group)
    else:
        run = read_run(path, out.notes, group)  # records the note and a missing run
        out.runs.append(run)



def read_reliability(run: Run, notes: list[str]):
    """reliability.csv as a DataFrame (`corrupted` as bool), or None with a note when absent or malformed."""
    import pandas as pd

    path = run.path / "reliability.csv"
    if run.missing or not path.is_file():
        notes.append(f"run '{run.label}' has no reliability.csv")
        return None
    try:
        df = pd.read_csv(path, keep_default_na=False, na_values=[""])
    except (OSError, ValueError) as err:
        notes.append(f"could not read {path}: {err}")
        return None
    lacking = [c for c in ("scene", "frame", "R", "corrupted") if c not in df.columns]
    if lacking:
        notes.append(f"{path} lacks column(s) {', '.join(lacking)}")
        return None
    df["corrupted"] = df["corrupted"].map(lambda v: str(v).strip().lower() in ("1", "true", "yes"))
    return df


def _is_staging(path: Path) -> bool:
    """`.NAME.partial-PID` / `.NAME.old-PID`: rctad.utils.rundir's staging folders, never a finished run."""
    import re
    return re.fullmatch(r"\..+\.(partial|old)-\d+(-\d+)?", Path(path).resolve().name) is not None
