"""The one runner of a set of conditions (rctad/evaluation/conditions.py), which the corruption grid,
the nuScenes-C grid, the ablation and the ego-MLP baseline write through: the parent is staged and
refused when it holds a run, progress is announced on the main rank only, futures are awaited, the
summary files are written atomically, and a failure leaves the old run (or nothing), no half parent."""
import json
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor

import pytest

from rctad.errors import UserError
from rctad.evaluation.conditions import Condition, run_conditions
from rctad.evaluation.overlap import done


def _writer(name: str, value: dict):
    """A condition's run: writes metrics.json into its folder and returns the metrics."""
    def run(folder):
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "metrics.json").write_text(json.dumps(value))
        return value
    return run


def _summary(metrics: dict) -> dict:
    return {"summary.json": {"tags": list(metrics), "total": sum(m["x"] for m in metrics.values())}}


def _leftovers(tmp_path):
    return sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("."))


def test_conditions_run_in_order_into_the_staged_parent_and_the_summary_is_written(tmp_path):
    out, seen, folders = tmp_path / "grid", [], []

    def run_b(folder):
        folders.append(folder)
        assert folder.parent.name.startswith(".grid.partial-") and not out.exists()   # staged, not in place yet
        return done(_writer("b", {"x": 2})(folder))                                  # a future is awaited too

    result = run_conditions(out, [Condition("a", _writer("a", {"x": 1})), Condition("b", run_b)], _summary,
                            on_condition=seen.append)
    assert seen == ["a", "b"] and folders[0].name == "b"
    assert result == {"summary.json": {"tags": ["a", "b"], "total": 3}}
    assert sorted(p.name for p in out.iterdir()) == ["a", "b", "summary.json"]
    from rctad.utils.io import atomic_write_json
    atomic_write_json(tmp_path / "same.json", result["summary.json"])   # the bytes of every summary file
    assert (out / "summary.json").read_bytes() == (tmp_path / "same.json").read_bytes()
    assert json.loads((out / "b" / "metrics.json").read_text()) == {"x": 2}
    assert _leftovers(tmp_path) == []                                    # no lock, no staging folder left


def test_an_existing_run_is_refused_before_any_condition_runs_unless_overwrite(tmp_path):
    out = tmp_path / "grid"
    out.mkdir()
    (out / "metrics.json").write_text("old")
    ran = []
    with pytest.raises(UserError, match=f"--out '{out}' already holds a run; pass --overwrite to replace it as a whole"):
        run_conditions(out, [Condition("a", lambda folder: ran.append(folder) or {"x": 1})], _summary)
    assert ran == [] and [p.name for p in out.iterdir()] == ["metrics.json"] and _leftovers(tmp_path) == []
    run_conditions(out, [Condition("a", _writer("a", {"x": 1}))], _summary, overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == ["a", "summary.json"]   # replaced as a whole
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("where", ["condition", "future", "summary", "second summary file"])
def test_a_failure_leaves_the_old_run_and_no_half_written_parent(tmp_path, monkeypatch, where):
    out = tmp_path / "grid"
    out.mkdir()
    (out / "summary.json").write_text("the old run")

    def failing(folder):
        if where == "future":
            fut = Future()
            fut.set_exception(UserError("scoring failed"))
            return fut
        raise UserError("condition failed")

    summarise = _summary
    if where == "summary":
        def summarise(metrics):
            raise UserError("summary failed")
    elif where == "second summary file":
        import rctad.evaluation.conditions as conditions
        real, calls = conditions.atomic_write_json, []

        def write(path, value):
            calls.append(path.name)
            if len(calls) == 2:
                raise UserError("disk full")
            real(path, value)
        monkeypatch.setattr(conditions, "atomic_write_json", write)
        summarise = lambda metrics: {"grid.json": {}, "robustness.json": {}}   # noqa: E731
    conds = [Condition("a", _writer("a", {"x": 1}))]
    if where in ("condition", "future"):
        conds.append(Condition("b", failing))
    with pytest.raises(UserError, match="failed|disk full"):
        run_conditions(out, conds, summarise, overwrite=True)
    assert [p.name for p in out.iterdir()] == ["summary.json"] and (out / "summary.json").read_text() == "the old run"
    assert _leftovers(tmp_path) == []


def test_a_failing_condition_waits_for_the_scoring_still_writing_into_the_parent(tmp_path):
    """Condition a's scoring runs in a worker while b fails: the staging folder is removed only once a's
    scoring has finished, so nothing is written into it afterwards and no partial folder comes back."""
    out, started = tmp_path / "grid", threading.Event()

    def slow(folder):
        started.set()
        time.sleep(0.3)
        return _writer("a", {"x": 1})(folder)

    with ThreadPoolExecutor(max_workers=1) as pool:
        futures = []

        def queued(folder):
            futures.append(pool.submit(slow, folder))
            return futures[-1]

        def failing(folder):
            started.wait(5)
            raise UserError("inference failed")

        with pytest.raises(UserError, match="inference failed"):
            run_conditions(out, [Condition("a", queued), Condition("b", failing)], _summary)
        assert futures[0].done()
    time.sleep(0.1)
    assert not out.exists() and _leftovers(tmp_path) == []


def test_a_rank_other_than_the_main_one_writes_nothing_and_announces_nothing(tmp_path):
    out, seen, folders = tmp_path / "grid", [], []

    def run(folder):
        folders.append(folder)
        return {"x": 5}

    result = run_conditions(out, [Condition("a", run)], _summary, is_main=False, on_condition=seen.append)
    assert result == {"summary.json": {"tags": ["a"], "total": 5}}   # the same summary on every rank
    assert seen == [] and folders == [out / "a"] and not out.exists() and _leftovers(tmp_path) == []


def test_a_condition_may_write_the_parent_itself_and_names_are_distinct(tmp_path):
    out = tmp_path / "ego"
    run_conditions(out, [Condition("ego-mlp", _writer("", {"x": 1}), dir="")],
                   lambda m: {"summary.json": m["ego-mlp"]})
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "summary.json"]
    ran = []
    for conds in ([Condition("a", ran.append), Condition("a", ran.append)],
                  [Condition("a", ran.append, dir="x"), Condition("b", ran.append, dir="x")]):
        with pytest.raises(UserError, match="two conditions of one run share the (name 'a'|folder 'x')"):
            run_conditions(tmp_path / "twice", conds, _summary)
    assert ran == [] and not (tmp_path / "twice").exists()
