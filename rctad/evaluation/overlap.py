"""Scoring of one evaluation overlapped with the inference of the next, on the machine's other core.

An evaluation is inference (torch: the model over the split) and then writing the prediction files
and scoring them (NumPy and the devkit, one Python thread). A grid, its RCA-off twin and an ablation
run many evaluations one after the other; inside `overlapped_scoring()` the second half of each runs
in one worker process while the main process goes on with the next inference
(`rctad.evaluation.runner.evaluate_later`). The worker writes and scores exactly what the inline
path does, from the same pickled predictions with the same code, so every file and metric is the
same bytes (tests/evaluation/test_overlap.py); only the order in which the run folders appear changes.

    with overlapped_scoring():
        pending = [evaluate_later(req) for req in requests]   # inference now, scoring queued
        metrics = [p.result() for p in pending]                # waits for the worker

Outside the block (and under torchrun) `evaluate_later` scores inline and returns a finished result.
"""
from __future__ import annotations

import contextlib
import multiprocessing
import sys
import types
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from typing import Callable, Iterator

_POOL: list[Executor] = []


def scoring_pool() -> Executor | None:
    """The worker of the innermost `overlapped_scoring()` block, or None."""
    return _POOL[-1] if _POOL else None


def done(value) -> Future:
    """A finished future holding `value` (what `evaluate_later` returns without a worker)."""
    fut: Future = Future()
    fut.set_result(value)
    return fut


def run_or_submit(fn: Callable, *args) -> Future:
    """`fn(*args)` in the worker when one is active, else now."""
    pool = scoring_pool()
    return pool.submit(fn, *args) if pool is not None else done(fn(*args))


@contextlib.contextmanager
def overlapped_scoring(enabled: bool = True) -> Iterator[Executor | None]:
    """One scoring worker (a spawned process: no torch threads are forked) for the block; nested
    blocks join the outer one. On leaving, the queued scorings finish first; on an error (or Ctrl-C)
    the ones not started are dropped."""
    if not enabled or _POOL:
        yield scoring_pool()
        return
    from rctad.data.nusc import keep_tables_open
    pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"),
                               initializer=keep_tables_open)   # the worker scores only: tables read once
    with _main_not_rerun():
        pool.submit(int).result()   # the worker starts now (a spawn pool starts it at the first submit)
    _POOL.append(pool)
    failed = True
    try:
        yield pool
        failed = False
    finally:
        _POOL.pop()
        pool.shutdown(wait=True, cancel_futures=failed)


@contextlib.contextmanager
def _main_not_rerun() -> Iterator[None]:
    """Start the worker without the parent's `__main__`: a spawned child otherwise runs the parent's
    main script again (multiprocessing's "safe importing of the main module"), and a script that calls
    `run_demo` without an `if __name__ == "__main__"` guard would run the demo a second time inside the
    worker. The worker needs only rctad's functions, which it imports by name."""
    main = sys.modules.get("__main__")
    sys.modules["__main__"] = types.ModuleType("__main__")   # no __file__, no __spec__: nothing to rerun
    try:
        yield
    finally:
        if main is not None:
            sys.modules["__main__"] = main
