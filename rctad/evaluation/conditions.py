"""Running a set of conditions into one parent folder: the one skeleton of a corruption grid
(`rctad.evaluation.grid`), a grid over nuScenes-C folders (`rctad.evaluation.nuscenes_c`), an
ablation (`rctad.ablation.run`) and a baseline's run (`rctad.baselines.run`: a set of one condition
written into the parent itself).

    summaries = run_conditions(out, [Condition(tag, run), ...], summarise,
                               overwrite=False, is_main=True, on_condition=None)

- The parent is one unit (`rctad.utils.rundir.run_directory`): built in `.NAME.partial-PID` beside
  `out` under `out`'s lock and renamed into place when complete; an existing run is refused unless
  `overwrite` ("--out 'X' already holds a run; pass --overwrite ..."), which replaces it as a whole.
- The conditions run in order. Before each, `on_condition(tag)` (the main rank only); then
  `run(folder)` with the condition's folder inside the staging folder (`tag`, or `Condition.dir`;
  "" is the parent itself) returns its metrics dict, or a `concurrent.futures.Future` of it
  (`rctad.evaluation.runner.evaluate_later` inside an `overlapped_scoring()` block).
- Then the futures are awaited in order, `summarise({tag: metrics})` (in condition order) returns
  `{file name: JSON value}`, and the main rank writes each file atomically into the parent before it
  moves into place. Every rank returns those summaries.
- A failure anywhere (a condition, a scoring in the worker, the summary) removes the staging folder
  once the scorings already running have finished (the ones not started are cancelled), so nothing
  writes into it afterwards: `out` keeps its old run, or stays absent.

Checks of the request itself (schedules, baselines, protocols) are the caller's, before this is called.
"""
from __future__ import annotations

from concurrent.futures import Future, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from rctad.errors import UserError
from rctad.evaluation.overlap import done
from rctad.utils.io import atomic_write_json
from rctad.utils.rundir import run_directory


@dataclass(frozen=True)
class Condition:
    """One condition of a set: `tag` names it (progress, the results' key, its folder by default);
    `run(folder)` writes its run there and returns its metrics dict or a Future of it."""
    tag: str
    run: Callable[[Path], Any]
    dir: str | None = None          # its folder under the parent, if not `tag` ("": the parent itself)

    @property
    def folder(self) -> str:
        return self.tag if self.dir is None else self.dir


def run_conditions(out: str | Path, conditions: list[Condition],
                   summarise: Callable[[dict[str, Any]], dict[str, Any]], *, overwrite: bool = False,
                   is_main: bool = True, on_condition: Callable[[str], Any] | None = None) -> dict[str, Any]:
    """Run `conditions` into the staged parent `out` and write the files `summarise` returns (module
    docstring); returns `summarise`'s dict."""
    conditions = list(conditions)
    _check_distinct(conditions)
    with run_directory(Path(out), overwrite, enabled=is_main) as staged:
        pending: list[tuple[str, Future]] = []
        try:
            for c in conditions:
                if on_condition is not None and is_main:
                    on_condition(c.tag)
                pending.append((c.tag, _as_future(c.run(staged / c.folder))))   # folder "": staged itself
            summaries = summarise({tag: fut.result() for tag, fut in pending})
            if is_main:
                for name, value in summaries.items():
                    atomic_write_json(staged / name, value)
        except BaseException:
            _settle([fut for _, fut in pending])
            raise
    return summaries


def _check_distinct(conditions: list[Condition]) -> None:
    """Two conditions of one set may not share a tag or a folder (the second would meet the first's run)."""
    for key, what in ((lambda c: c.tag, "name"), (lambda c: c.folder, "folder")):
        seen: set[str] = set()
        for c in conditions:
            if key(c) in seen:
                raise UserError(f"two conditions of one run share the {what} '{key(c)}'; name each once")
            seen.add(key(c))


def _as_future(value) -> Future:
    return value if isinstance(value, Future) else done(value)


def _settle(futures: list[Future]) -> None:
    """Cancel the scorings not started and wait for the running ones (their errors are not this one's)."""
    for fut in futures:
        fut.cancel()
    wait(futures)
