"""Multi-rank rules of issue 23 on gloo (CPU), in the default suite: one rank's clock running ahead
(every rank stops at the same step, item 5), a 2-rank resume restoring each rank's own stream state
(item 10), the end-of-stage statistics (precise BN, RCA calibration) with a rank that has no scene
(items 8 and 9), and a 3-rank corruption grid whose rank 0 scores longer than the default group's
timeout (item 6).

Kept fast (docs/gpu.md): a micro model (`MICRO_MODEL`) on the suite's small data set, one or two
steps, one thread per rank, and ranks forked from the test process (torch, dynamo and the devkit are
imported once, not per rank). A rank that hangs fails the test at `DEADLINE_S` instead of blocking
the suite: every collective runs under a short timeout."""
import datetime
import json
import os
import socket
import time
from pathlib import Path

import pytest
import torch
import torch.multiprocessing as mp

from conftest import MICRO_MODEL

DEADLINE_S = 120.0             # per spawn: far above the ~10-20 s a spawn takes on 2 busy cores
GROUP_TIMEOUT_S = 60.0         # every collective of the default and the object group (a hang fails)


def _overrides(dataroot, extra=()) -> list[str]:
    return [*MICRO_MODEL, f"data.dataroot={dataroot}", "data.train_split=synth_train", "data.val_split=synth_val",
            *extra]


@pytest.fixture(scope="module")
def micro_checkpoint(small_dataroot, tmp_path_factory) -> Path:
    """The micro model after one stage-1 step (one process; the end-of-stage BatchNorm and RCA
    statistics are left out: the calibration test measures them itself)."""
    from rctad.config import build_config, parse_sets
    from rctad.train import loop
    cfg = build_config("tiny", overrides=parse_sets(_overrides(small_dataroot, ["train.stage=1", "train.stage1_steps=1"])))
    with pytest.MonkeyPatch.context() as mp_:
        mp_.setattr(loop, "settle_statistics", lambda *a, **k: None)
        return loop.train(cfg, tmp_path_factory.mktemp("micro_ckpt"), show_progress=False).final_checkpoint


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _join(rank: int, world: int, port: int, timeout_s: float = GROUP_TIMEOUT_S) -> None:
    """Join a gloo group as torchrun would describe it, one thread, collectives under `timeout_s`."""
    from rctad.runtime import distributed
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world),
                      LOCAL_RANK=str(rank), OMP_NUM_THREADS="1")
    torch.set_num_threads(1)            # 2 cores: OpenMP barriers of several threads per rank starve
    distributed.OBJECT_TIMEOUT = datetime.timedelta(seconds=GROUP_TIMEOUT_S)   # a hang there fails too
    torch.distributed.init_process_group("gloo", timeout=datetime.timedelta(seconds=timeout_s))


def _import_once() -> None:
    """What the ranks import, imported before they fork (a few seconds of CPU each, otherwise per rank)."""
    import nuscenes.eval.detection.evaluate  # noqa: F401
    import nuscenes.eval.tracking.evaluate  # noqa: F401
    import nuscenes.map_expansion.map_api  # noqa: F401
    import nuscenes.nuscenes  # noqa: F401
    import torch._dynamo  # noqa: F401  (torch.optim imports it on first use)
    import rctad.evaluation.runner, rctad.model, rctad.pipeline  # noqa: F401, E401


def _spawn(fn, world: int, *args) -> None:
    """Run fn(rank, world, port, *args) in `world` forked ranks; a rank's exception fails the test, and
    so does a rank still running after DEADLINE_S (its collectives hang)."""
    _import_once()
    ctx = mp.start_processes(fn, args=(world, _free_port(), *args), nprocs=world, join=False, start_method="fork")
    end = time.monotonic() + DEADLINE_S
    while not ctx.join(timeout=0.5):
        if time.monotonic() > end:
            for p in ctx.processes:
                p.kill()
            pytest.fail(f"{world} ranks still running after {DEADLINE_S:.0f} s: a collective hangs")


# ---- items 5 and 10: one decision to stop, each rank's own state in last.pt --------------------
def _train_rank(rank, world, port, dataroot, run_dir, resume, result_dir):
    from rctad.config import build_config, parse_sets
    from rctad.train import loop

    _join(rank, world, port)
    cfg = build_config("tiny", overrides=parse_sets(_overrides(dataroot, [
        "train.stage=1", "train.stage1_steps=2", "train.batch_size=1"])))
    if not resume and rank == 1:       # rank 1's clock jumps 1e6 s ahead once it has made its first step
        step, real_monotonic, ahead = loop._optimiser_step, time.monotonic, [0.0]

        def step_then_jump(*a, **k):
            out = step(*a, **k)
            ahead[0] = 1e6
            return out
        loop._optimiser_step = step_then_jump
        loop.time = type("Clock", (), {"monotonic": staticmethod(lambda: real_monotonic() + ahead[0])})
    restored = []
    if resume:
        move = loop.move_state

        def capture(state, device):    # what this rank's temporal state holds right after the restore
            state = move(state, device)
            restored.append([slot.prev_final.clone() for slot in state.slots])
            return state
        loop.move_state = capture
    result = loop.train(cfg, run_dir, resume=resume, time_budget_s=None if resume else 1e5, show_progress=False)
    s = result.stages[0]
    torch.save({"step": s.step, "stopped_by": s.stopped_by, "prev_final": restored[0] if restored else None},
               Path(result_dir) / f"rank{rank}_{int(resume)}.pt")


def test_ranks_stop_together_and_resume_each_with_its_own_state(small_dataroot, tmp_path):
    from rctad.runtime.checkpoint import load_checkpoint
    from rctad.train.state_io import from_plain

    run = tmp_path / "run"
    _spawn(_train_rank, 2, str(small_dataroot), str(run), False, str(tmp_path))
    first = [torch.load(tmp_path / f"rank{r}_0.pt", weights_only=True) for r in range(2)]
    assert [(f["step"], f["stopped_by"]) for f in first] == [(1, "time_budget")] * 2, first
    ckpt = load_checkpoint(run / "last.pt")
    assert ckpt["step"] == 1 and [p["sampler"]["rank"] for p in ckpt["ranks"]] == [0, 1]
    saved = [from_plain(p["stream_state"]).slots[0].prev_final for p in ckpt["ranks"]]
    assert not torch.equal(saved[0], saved[1]), "each rank plays its own scene"

    _spawn(_train_rank, 2, str(small_dataroot), str(run), True, str(tmp_path))
    for r in range(2):
        again = torch.load(tmp_path / f"rank{r}_1.pt", weights_only=True)
        assert again["step"] == 2 and torch.equal(again["prev_final"][0], saved[r]), f"rank {r}"


# ---- items 8 and 9: more ranks than calibration scenes --------------------------------------------
def _calibration_rank(rank, world, port, checkpoint, dataroot, result_dir):
    from rctad.config import parse_sets
    from rctad.runtime.model_io import load_model_for_eval
    from rctad.train.calibrate import calibrate_reliability
    from rctad.train.precise_bn import recompute_batchnorm_stats

    _join(rank, world, port)
    model, cfg = load_model_for_eval(Path(checkpoint), parse_sets(_overrides(dataroot)), torch.device("cpu"))
    played = recompute_batchnorm_stats(model, cfg, Path(dataroot), rank=rank, world=world)
    norm = next(m for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d))
    calib = calibrate_reliability(model, cfg, Path(dataroot), rank=rank, world=world)
    torch.save({"calib": calib, "played": played, "bn_mean": norm.running_mean.clone()},
               Path(result_dir) / f"calib{rank}.pt")


def test_calibration_and_precise_bn_with_more_ranks_than_scenes(micro_checkpoint, small_dataroot, tmp_path):
    import math
    _spawn(_calibration_rank, 3, str(micro_checkpoint), str(small_dataroot), str(tmp_path))   # 2 training scenes
    got = [torch.load(tmp_path / f"calib{r}.pt", weights_only=True) for r in range(3)]
    assert [g["played"] for g in got] == [8, 8, 0], "rank 2's padding steps are not played (item 9)"
    assert all(torch.equal(g["bn_mean"], got[0]["bn_mean"]) for g in got) and got[0]["bn_mean"].isfinite().all()
    calib = got[0]["calib"]
    values = [*calib["reference"].values(), *calib["floor"].values()]
    assert len(values) == 10 and all(math.isfinite(v) for v in values), calib   # rank 2's NaN left out (item 8)
    assert got[1]["calib"] == got[2]["calib"] == calib, "every rank holds the same calibration"


# ---- item 6: evaluation under torchrun with a slow scorer ---------------------------------------
SHORT_TIMEOUT_S = 6.0          # the default group's timeout here (NCCL's watchdog, scaled down)
SLOW_SCORER_S = 9.0            # rank 0's first scoring takes longer than that


def _grid_rank(rank, world, port, checkpoint, dataroot, out, result_dir):
    from rctad.config import parse_sets
    from rctad.evaluation import scoring
    from rctad.evaluation.grid import evaluate_grid
    from rctad.evaluation.grid_spec import GridSpec
    from rctad.evaluation.request import EvalRequest
    from rctad.utils import io

    _join(rank, world, port, timeout_s=SHORT_TIMEOUT_S)
    score, calls = scoring.score_predictions, []

    def slow(*a, **k):                 # ranks 1 and 2 wait for it in the object group, not the default one
        calls.append(1)
        if len(calls) == 1:
            time.sleep(SLOW_SCORER_S)
        return score(*a, **k)
    scoring.score_predictions = slow
    written, atomic_path = [], io.atomic_path

    def recording(path, *a, **k):      # every atomic write (grid.json, metrics.json, ...) passes here
        written.append(Path(path).name)
        return atomic_path(path, *a, **k)
    io.atomic_path = recording
    req = EvalRequest(checkpoint=Path(checkpoint), out=Path(out), overrides=parse_sets(_overrides(dataroot)),
                      device="cpu")
    rob = evaluate_grid(req, GridSpec(corrupt="camera_crash", severities=(3,)))
    torch.save({"robustness": rob, "scored": len(calls), "written": written, "initialised": torch.distributed.is_initialized()},
               Path(result_dir) / f"grid{rank}.pt")


def test_three_rank_grid_with_a_slow_scorer(micro_checkpoint, small_dataroot, tmp_path):
    out = tmp_path / "grid"
    _spawn(_grid_rank, 3, str(micro_checkpoint), str(small_dataroot), str(out), str(tmp_path))
    got = [torch.load(tmp_path / f"grid{r}.pt", weights_only=False) for r in range(3)]
    assert [g["scored"] for g in got] == [2, 0, 0], "rank 0 alone scores, once per condition"
    assert got[1]["written"] == got[2]["written"] == [] and {"grid.json", "robustness.json"} <= set(got[0]["written"])
    assert got[0]["robustness"] == got[1]["robustness"] == got[2]["robustness"]   # rank 0's, on every rank
    assert json.loads((out / "robustness.json").read_text()) == got[0]["robustness"]
    assert "detection" in json.loads((out / "clean" / "metrics.json").read_text()), "scored, not empty metrics"
    assert sorted(p.name for p in out.iterdir()) == ["camera_crash-s3", "clean", "grid.json", "robustness.json"]
    assert not any(g["initialised"] for g in got), "the outermost session destroys the process group"
