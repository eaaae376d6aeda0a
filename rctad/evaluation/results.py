"""The metrics.json record of a run directory (docs/interfaces.md §4), typed at its top level and in its
task blocks, and `dig`, the one nested lookup into result dicts (evaluation's summaries and grids, and
`rctad.reports`).

`RunMetrics` holds the blocks every writer puts there: one per row of the task table
(rctad/evaluation/tasks.py; None where the task was not scored), `protocols` (the reference protocols
side by side) and `inputs` (the prediction-file check), all written by whatever scores predictions
(`rctad eval`, `rctad score`, `rctad baseline`); `run` (how the run was made), `reliability` (RCA's
summary, `rctad eval`) and `runtime` (`rctad bench`, which scores no task). `to_dict` writes exactly the
keys a writer set, in the order above, so the bytes of metrics.json are those of the plain dict it
replaces (the devkit's `DetectionMetrics.serialize` / `deserialize` is the model); `from_dict` reads any
metrics.json back, each task block as its row's record (`metrics.detection` is a `DetectionResult`,
`metrics.planning` a `PlanningMetrics`, ...) where the block has that record's shape, else as the dict
it is (an older writer's; rctad/evaluation/block.py), and keeps keys it does not know in `extra`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from rctad.evaluation import tasks
from rctad.evaluation.block import as_dict, typed

_OTHER_SCORED = ("protocols", "inputs")        # with the task blocks: present together, or not at all (a bench run)
_OPTIONAL = ("run", "reliability", "runtime")  # present where set


def dig(data: Any, *keys: str) -> Any:
    """data[k1][k2]...; None where a level is missing, null or not a mapping (a task record is read as its
    `to_dict()`)."""
    for key in keys:
        data = as_dict(data)
        if not isinstance(data, dict) or data.get(key) is None:
            return None
        data = data[key]
    return data


def number(value: Any) -> float | None:
    """A metric as a float; None stays None."""
    return None if value is None else float(value)


@dataclass
class RunMetrics:
    blocks: dict[str, Any] = field(default_factory=dict)  # task name -> its record (a dict where of another shape), None
    protocols: dict | None = None
    inputs: dict | None = None
    run: dict | None = None
    reliability: dict | None = None
    runtime: dict | None = None
    scored: bool = True                                  # the task blocks are part of the record
    extra: dict[str, Any] = field(default_factory=dict)  # keys of another writer, kept as they are

    def __getattr__(self, name: str) -> Any:
        """`metrics.detection`, `metrics.planning`, ...: the block of a task of the table (None: not scored)."""
        if not name.startswith("_") and name in tasks.names():
            return self.__dict__.get("blocks", {}).get(name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def task(self, name: str) -> Any:
        """The block of task `name` (its record, a dict of another shape, or None)."""
        return self.blocks.get(name)

    def to_dict(self) -> dict:
        out: dict[str, Any] = {}
        if self.scored:
            out.update({name: as_dict(self.blocks.get(name)) for name in tasks.names()})
            out.update({k: getattr(self, k) for k in _OTHER_SCORED})
        out.update({k: getattr(self, k) for k in _OPTIONAL if getattr(self, k) is not None})
        return {**out, **self.extra}

    @classmethod
    def from_dict(cls, data: dict) -> "RunMetrics":
        names = tasks.names()
        blocks = {t.name: typed(t.record, data[t.name]) for t in tasks.TASKS if t.name in data}
        known = set(names) | set(_OTHER_SCORED) | set(_OPTIONAL)
        return cls(blocks, **{k: data[k] for k in (*_OTHER_SCORED, *_OPTIONAL) if k in data},
                   scored=any(k in data for k in (*names, *_OTHER_SCORED)),
                   extra={k: v for k, v in data.items() if k not in known})

    def value(self, section: str, *keys: str) -> float | None:
        """A number of one block, e.g. value("planning", "L2", "avg"); None where it is absent."""
        if section in tasks.names():
            return number(dig(self.blocks.get(section), *keys))
        return number(dig(getattr(self, section) if section in _OTHER_SCORED + _OPTIONAL else self.extra.get(section), *keys))

    @property
    def nds(self) -> float | None:
        return self.value("detection", "NDS")

    @property
    def map(self) -> float | None:
        """Detection mAP."""
        return self.value("detection", "mAP")

    @property
    def corruption(self) -> dict | None:
        """run.corruption: what was done to the images (None: a clean run)."""
        return dig(self.run, "corruption")
