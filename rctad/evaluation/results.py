"""The metrics.json record of a run directory (docs/interfaces.md §4), typed at its top level, and `dig`,
the one nested lookup into result dicts (evaluation's summaries and grids, and `rctad.reports`).

`RunMetrics` holds the blocks every writer puts there: the six task blocks (each task's own `to_dict`;
None where the task was not scored), `protocols` (the reference protocols side by side) and `inputs`
(the prediction-file check), all three written by whatever scores predictions (`rctad eval`,
`rctad score`, `rctad baseline`); `run` (how the run was made), `reliability` (RCA's summary, `rctad
eval`) and `runtime` (`rctad bench`, which scores no task). `to_dict` writes exactly the keys a writer
set, in the order above, so the bytes of metrics.json are those of the plain dict it replaces
(the devkit's `DetectionMetrics.serialize` / `deserialize` is the model); `from_dict` reads any
metrics.json back, keeping keys it does not know in `extra`.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

TASKS = ("detection", "tracking", "planning", "motion", "segmentation", "mapping")
_SCORED = (*TASKS, "protocols", "inputs")      # present together, or not at all (a bench run)
_OPTIONAL = ("run", "reliability", "runtime")  # present where set


def dig(data: Any, *keys: str) -> Any:
    """data[k1][k2]...; None where a level is missing, null or not a mapping."""
    for key in keys:
        if not isinstance(data, dict) or data.get(key) is None:
            return None
        data = data[key]
    return data


def number(value: Any) -> float | None:
    """A metric as a float; None stays None."""
    return None if value is None else float(value)


@dataclass
class RunMetrics:
    detection: dict | None = None
    tracking: dict | None = None
    planning: dict | None = None
    motion: dict | None = None
    segmentation: dict | None = None
    mapping: dict | None = None
    protocols: dict | None = None
    inputs: dict | None = None
    run: dict | None = None
    reliability: dict | None = None
    runtime: dict | None = None
    scored: bool = True                                  # the task blocks are part of the record
    extra: dict[str, Any] = field(default_factory=dict)  # keys of another writer, kept as they are

    def to_dict(self) -> dict:
        out: dict[str, Any] = {}
        if self.scored:
            out.update({k: getattr(self, k) for k in _SCORED})
        out.update({k: getattr(self, k) for k in _OPTIONAL if getattr(self, k) is not None})
        return {**out, **self.extra}

    @classmethod
    def from_dict(cls, data: dict) -> "RunMetrics":
        known = {f.name for f in dataclasses.fields(cls)} - {"scored", "extra"}
        return cls(**{k: v for k, v in data.items() if k in known}, scored=any(k in data for k in _SCORED),
                   extra={k: v for k, v in data.items() if k not in known})

    def value(self, section: str, *keys: str) -> float | None:
        """A number of one block, e.g. value("planning", "L2", "avg"); None where it is absent."""
        return number(dig(getattr(self, section) if section in _SCORED + _OPTIONAL else self.extra.get(section), *keys))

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
