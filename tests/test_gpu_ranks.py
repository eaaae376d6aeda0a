"""Multi-rank rules of issue 23 on gloo (CPU), with the small data and model of conftest.py: one rank's
clock running ahead (the ranks stop together), a 2-rank resume restoring each rank's own stream state,
a 3-rank corruption grid whose rank 0 scores slower than the default group's timeout, and the
calibration mean with more ranks than calibration scenes. Kept few and small: each spawns processes."""
import datetime
import os
import socket
import time
from pathlib import Path

import pytest
import torch
import torch.multiprocessing as mp

from conftest import small_overrides

pytestmark = pytest.mark.multirank   # not in the default run: `pytest -m multirank` (README, "Set up")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _join(rank: int, world: int, port: int, timeout_s: float | None = None) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world),
                      LOCAL_RANK=str(rank), OMP_NUM_THREADS="1")
    torch.set_num_threads(1)
    if timeout_s is not None:   # a short default-group timeout: a rank left waiting there fails fast
        torch.distributed.init_process_group("gloo", timeout=datetime.timedelta(seconds=timeout_s))


def _spawn(fn, world: int, *args) -> None:
    mp.start_processes(fn, args=(world, _free_port(), *args), nprocs=world, join=True, start_method="spawn")


# ---- items 5 and 10: one decision to stop, each rank's own state in last.pt --------------------
def _train_rank(rank, world, port, dataroot, run_dir, resume, result_dir):
    from rctad.config import build_config, parse_sets
    from rctad.train import loop

    _join(rank, world, port)
    cfg = build_config("tiny", overrides=parse_sets(small_overrides(dataroot, [
        "train.stage=1", "train.stage1_steps=4", "train.ckpt_every=1", "train.batch_size=1"])))
    if not resume and rank == 1:            # rank 1's clock jumps 1e6 s ahead after its 5th reading
        real, calls = time.monotonic, [0]

        def ahead():
            calls[0] += 1
            return real() + (1e6 if calls[0] > 5 else 0.0)
        loop.time.monotonic = ahead
    restored = []
    if resume:
        move = loop.move_state
        def capture(state, device):         # the state object lives on: copy what it held at the restore
            state = move(state, device)
            restored.append([sl.prev_final.clone() for sl in state.slots])
            return state
        loop.move_state = capture
    result = loop.train(cfg, run_dir, resume=resume, time_budget_s=None if resume else 1e5, show_progress=False)
    s = result.stages[0]
    torch.save({"step": s.step, "stopped_by": s.stopped_by,
                "prev_final": restored[0] if restored else None},
               Path(result_dir) / f"rank{rank}_{int(resume)}.pt")


def test_ranks_stop_together_and_resume_each_with_its_own_state(small_dataroot, tmp_path):
    from rctad.runtime.checkpoint import load_checkpoint
    from rctad.train.state_io import from_plain

    run = tmp_path / "run"
    _spawn(_train_rank, 2, str(small_dataroot), str(run), False, str(tmp_path))
    first = [torch.load(tmp_path / f"rank{r}_0.pt") for r in range(2)]
    assert [(f["step"], f["stopped_by"]) for f in first] == [(first[1]["step"], "time_budget")] * 2, first
    assert 1 <= first[0]["step"] < 4
    ckpt = load_checkpoint(run / "last.pt")
    assert [p["sampler"]["rank"] for p in ckpt["ranks"]] == [0, 1]
    saved = [from_plain(p["stream_state"]).slots[0].prev_final for p in ckpt["ranks"]]
    assert not torch.equal(saved[0], saved[1]), "each rank plays its own scene"

    _spawn(_train_rank, 2, str(small_dataroot), str(run), True, str(tmp_path))
    for r in range(2):
        again = torch.load(tmp_path / f"rank{r}_1.pt")
        assert again["step"] == 4 and torch.equal(again["prev_final"][0], saved[r]), f"rank {r}"


# ---- items 6 and 8: a slow scorer, ranks without calibration scenes ------------------------------
def _grid_rank(rank, world, port, checkpoint, dataroot, out, result_dir):
    from rctad.evaluation import predictions
    from rctad.evaluation.grid import GridSpec, evaluate_grid
    from rctad.evaluation.runner import EvalRequest
    from rctad.runtime.distributed import DistInfo
    from rctad.train.calibrate import mean_over_measuring_ranks
    from rctad.config import parse_sets

    _join(rank, world, port, timeout_s=4.0)
    info = DistInfo(rank=rank, world=world)
    mine = torch.tensor([float(rank + 1), float("nan") if rank == 2 else 5.0], dtype=torch.float64)
    if rank == 2:
        mine[0] = float("nan")                         # rank 2 had no calibration scene
    calib = mean_over_measuring_ranks(mine, info).tolist()
    score = predictions.score_predictions

    def slow(*a, **k):                                  # rank 0 scores longer than the 4 s group timeout
        time.sleep(6.0)
        return score(*a, **k)
    predictions.score_predictions = slow
    overrides = parse_sets(small_overrides(Path(dataroot)))
    req = EvalRequest(checkpoint=Path(checkpoint), out=Path(out), overrides=overrides, device="cpu")
    rob = evaluate_grid(req, GridSpec(corrupt="camera_crash", severities=(3,)))
    torch.save({"calib": calib, "robustness": rob, "initialised": torch.distributed.is_initialized()},
               Path(result_dir) / f"grid{rank}.pt")


def test_three_rank_grid_with_a_slow_scorer(small_checkpoint, small_dataroot, tmp_path):
    out = tmp_path / "grid"
    _spawn(_grid_rank, 3, str(small_checkpoint), str(small_dataroot), str(out), str(tmp_path))
    got = [torch.load(tmp_path / f"grid{r}.pt", weights_only=False) for r in range(3)]
    assert [g["calib"] for g in got] == [[1.5, 5.0]] * 3          # NaN of the empty rank left out
    assert got[0]["robustness"] == got[1]["robustness"] == got[2]["robustness"]
    assert (out / "grid.json").is_file() and (out / "robustness.json").is_file()
    assert not any(g["initialised"] for g in got), "the outermost session destroys the process group"
    assert sorted(p.name for p in out.iterdir()) == ["camera_crash-s3", "clean", "grid.json", "robustness.json"]
