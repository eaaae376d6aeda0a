"""Overlapped scoring (rctad/evaluation/overlap.py): a grid and an ablation whose writing and scoring
ran in the worker process beside the next inference hold the same files and metrics as inline runs."""
import dataclasses
import json

from rctad.ablation import no_filo, tau_sweep
from rctad.ablation.run import run_ablation
from rctad.evaluation.grid import evaluate_grid
from rctad.evaluation.grid_spec import GridSpec
from rctad.evaluation.overlap import overlapped_scoring, scoring_pool
from rctad.evaluation.request import EvalRequest
from rctad.evaluation.runner import evaluate_later
from rctad.runtime.encoder_cache import shared_encoder_outputs


def _without_wall(metrics: dict) -> dict:
    return {**metrics, "run": {k: v for k, v in metrics["run"].items() if k != "wall_s"}}


def _files(root) -> dict:
    """Every file under `root` by relative path: metrics.json without its wall time, others as bytes."""
    out = {}
    for f in sorted(p for p in root.rglob("*") if p.is_file()):
        rel = str(f.relative_to(root))
        out[rel] = _without_wall(json.loads(f.read_text())) if f.name == "metrics.json" else f.read_bytes()
    return out


def _demo_like(base: EvalRequest, out, spec: GridSpec) -> None:
    evaluate_grid(dataclasses.replace(base, out=out / "grid"), spec)
    schedule = spec.schedule("motion_blur", 3, base.seed)
    run_ablation(dataclasses.replace(base, out=out / "ablate", corruption=schedule), [no_filo(), *tau_sweep([0.75])],
                 reuse={"tau_0.85": out / "grid" / "motion_blur-s3"})


def test_overlapped_grid_and_ablation_equal_inline_runs(small_checkpoint, small_dataroot, tmp_path):
    spec = GridSpec(corrupt="motion_blur", severities=(3,), frames="bursts:2:4")
    base = EvalRequest(checkpoint=small_checkpoint, out=tmp_path, device="cpu")
    _demo_like(base, tmp_path / "inline", spec)
    with shared_encoder_outputs(), overlapped_scoring() as pool:
        _demo_like(base, tmp_path / "overlapped", spec)
        assert len(pool._processes) == 1        # the scorings went to the worker
    inline, overlapped = _files(tmp_path / "inline"), _files(tmp_path / "overlapped")
    assert "grid/robustness.json" in inline and "ablate/no_filo/predictions/detection.json" in inline
    assert set(inline) == set(overlapped)
    for name in inline:   # a run's config.toml and run record name its own folder
        if name.endswith("config.toml"):
            continue
        a, b = inline[name], overlapped[name]
        if name.endswith("metrics.json"):
            a, b = json.dumps(a).replace("/inline/", "/X/"), json.dumps(b).replace("/overlapped/", "/X/")
        elif name.endswith("ablation.json"):
            a, b = a.replace(b"/inline/", b"/X/"), b.replace(b"/overlapped/", b"/X/")
        assert a == b, name


def test_without_a_block_evaluation_is_inline(small_checkpoint, tmp_path):
    assert scoring_pool() is None
    fut = evaluate_later(EvalRequest(checkpoint=small_checkpoint, out=tmp_path / "run", device="cpu"))
    assert fut.done() and fut.result()["detection"] is not None
    assert scoring_pool() is None


def test_an_error_in_the_worker_comes_back_as_the_same_user_error(tmp_path):
    import pytest
    from rctad.errors import UserError
    from rctad.evaluation.overlap import run_or_submit
    from rctad.utils.rundir import check_run_target
    target = tmp_path / "a_file"
    target.write_text("x")
    with overlapped_scoring():
        fut = run_or_submit(check_run_target, target, False)
        with pytest.raises(UserError, match="is a file"):
            fut.result()


def test_a_script_without_a_main_guard_is_not_rerun_by_the_worker(tmp_path):
    import subprocess
    import sys
    script, log = tmp_path / "unguarded.py", tmp_path / "runs.txt"
    script.write_text("from rctad.evaluation.overlap import overlapped_scoring, run_or_submit\n"
                      f"open({str(log)!r}, 'a').write('ran\\n')\n"
                      "with overlapped_scoring():\n"
                      "    assert run_or_submit(abs, -3).result() == 3\n")
    res = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert log.read_text() == "ran\n"
