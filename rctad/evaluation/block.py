"""A metrics.json block as a typed record: the few rules every task's record (`DetectionResult`,
`TrackingResult`, `PlanningMetrics`, `MotionResult`, `SegmentationResult`, `MappingResult`) follows, in
the style of the devkit's `DetectionMetrics.serialize` / `deserialize`.

- `to_dict()` writes the block's keys in one fixed order (the record's), then the keys it does not know
  (`extra`) in the order they came;
- `from_dict(block)` reads a block of that shape back (KeyError / TypeError / ValueError where the shape
  is another's);
- `typed(cls, block)` is the record where it writes back exactly the block it was read from (keys,
  their order, values, JSON types), else the block itself, unchanged: a metrics.json of an older writer
  or of another tool is still read and rewritten byte for byte, only not typed.
"""
from __future__ import annotations

import math
from typing import Any, Iterable


def known_and_extra(data: dict, keys: Iterable[str]) -> dict:
    """The keys of `data` that are not in `keys`, in their order (a record's `extra`)."""
    keys = set(keys)
    return {k: v for k, v in data.items() if k not in keys}


def same(a: Any, b: Any) -> bool:
    """a and b serialise to the same JSON: equal values, dict keys in the same order, booleans apart
    from numbers, NaN equal to NaN."""
    if isinstance(a, dict) or isinstance(b, dict):
        return (isinstance(a, dict) and isinstance(b, dict) and list(a) == list(b)
                and all(same(a[k], b[k]) for k in a))
    if isinstance(a, (list, tuple)) or isinstance(b, (list, tuple)):
        return (isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)) and len(a) == len(b)
                and all(same(x, y) for x, y in zip(a, b)))
    if isinstance(a, bool) or isinstance(b, bool) or a is None or b is None or isinstance(a, str):
        return type(a) is type(b) and a == b
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return type(a) is type(b) and a == b


def typed(cls, block: Any) -> Any:
    """`cls.from_dict(block)` where it writes `block` back exactly, else `block` as it is (None stays None)."""
    if not isinstance(block, dict):
        return block
    try:
        record = cls.from_dict(block)
    except (KeyError, TypeError, ValueError, AttributeError):
        return block
    return record if same(record.to_dict(), block) else block


def as_dict(block: Any) -> Any:
    """A block as the dict metrics.json holds: a record's `to_dict()`, anything else as it is."""
    return block if isinstance(block, dict) or not hasattr(block, "to_dict") else block.to_dict()
