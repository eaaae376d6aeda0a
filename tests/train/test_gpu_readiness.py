"""The CUDA / AMP / NCCL rules that can be checked without a GPU (issue 23, docs/gpu.md): collectives on
the run's device, resume state restored onto another device (tested on `meta`), GPU RNG restore with
fewer GPUs, native-bf16 choice, --device cuda:N, and the losses and cue heads under CPU bf16 autocast.
The multi-process gloo rules are in tests/train/test_gpu_ranks.py."""
import pytest
import torch

from rctad.model import build_model
from rctad.model.state import move_state
from rctad.model.tracker import InstanceMemory
from rctad.runtime import checkpoint as ckpt_io
from rctad.runtime import distributed, precision
from rctad.runtime.distributed import DistInfo
from rctad.train.state_io import from_plain, to_plain

from _model_batches import frame_batch, tiny_cfg


# ---- item 1: every tensor handed to a collective lives on the run's device ----------------------
def test_collectives_refuse_a_tensor_off_the_run_device():
    info = DistInfo(rank=0, world=2, device=torch.device("meta"))
    for reduce in (distributed.all_reduce_mean, distributed.all_reduce_sum):
        with pytest.raises(RuntimeError, match="this run's device is meta"):
            reduce(torch.ones(1), info)          # a CPU tensor in a (here: meta) device run


def test_the_finite_flag_is_made_on_the_run_device():
    from rctad.train.loop import finite_flag
    meta = DistInfo(rank=0, world=2, device=torch.device("meta"))
    assert finite_flag(torch.zeros((), device="meta"), meta).device.type == "meta"
    assert finite_flag(torch.tensor(float("nan")), DistInfo()).tolist() == [0.0]


# ---- item 2: the resumed stream state goes where a fresh run keeps it -------------------------
def _tensors(obj, path="state", host=False):
    """(path, tensor, kept on the host by the model) of every tensor in a state."""
    if torch.is_tensor(obj):
        yield path, obj, host
        return
    host = host or isinstance(obj, InstanceMemory)
    items = (obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, (list, tuple))
             else vars(obj).items() if hasattr(obj, "__dict__") else ())
    for k, v in items:
        yield from _tensors(v, f"{path}.{k}", host or k in ("pose", "prev_pose"))


def test_restored_stream_state_moves_to_the_run_device_except_the_host_parts():
    cfg = tiny_cfg()
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    state = model.init_state(2)
    with torch.no_grad():
        for t in range(3):
            _, state = model(frame_batch(cfg, b=2, t=t), state)
    restored = move_state(from_plain(to_plain(state)), torch.device("meta"))   # as on resume: CPU -> device
    found = list(_tensors(restored))
    for part in (".prev_final", ".rca.prev_occ", ".rca.buffer.", ".rca.bank.", ".tracker.", ".planner.", "pose"):
        assert any(part in p for p, _, _ in found), f"no {part} tensor in the state: the check would miss it"
    for path, t, host in found:
        assert t.device.type == ("cpu" if host else "meta"), path


# ---- item 3: GPU RNG states restored onto the GPUs visible now --------------------------------
def test_cuda_rng_restore_with_fewer_visible_gpus(monkeypatch):
    calls = []
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    monkeypatch.setattr(torch.cuda, "set_rng_state", lambda s, i: calls.append((int(s[0]), i)))
    saved = [torch.tensor([10 + i], dtype=torch.uint8) for i in range(4)]   # a 4-GPU run
    assert ckpt_io.set_cuda_rng_states(saved) == 1 and calls == [(10, 0)]
    assert ckpt_io.set_cuda_rng_states([]) == 0


# ---- item 7: bf16 only where native ------------------------------------------------------------
@pytest.mark.parametrize("capability, dtype", [((7, 0), torch.float16), ((7, 5), torch.float16),
                                               ((8, 0), torch.bfloat16), ((9, 0), torch.bfloat16)])
def test_autocast_dtype_is_bf16_only_where_native(monkeypatch, capability, dtype):
    monkeypatch.setattr(torch.cuda, "get_device_capability", lambda d=None: capability)
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: True)   # emulation counts there
    assert precision.autocast_dtype(torch.device("cuda", 0)) == dtype
    assert precision.autocast_dtype("cpu") == torch.bfloat16
    assert [precision.precision_name(d) for d in (None, torch.bfloat16, torch.float16)] == ["fp32", "bf16", "fp16"]


# ---- item 12: --device cuda:N is that GPU; bad devices are one clear line ----------------------
def test_single_process_device_is_honoured(monkeypatch):
    from rctad.errors import UserError
    monkeypatch.delenv("RANK", raising=False)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    chosen = []
    monkeypatch.setattr(torch.cuda, "set_device", lambda i: chosen.append(i))
    assert distributed.init_distributed("cuda:1").device == torch.device("cuda", 1) and chosen == [1]
    assert distributed.init_distributed("cpu").device == torch.device("cpu")
    with pytest.raises(UserError, match="2 CUDA device"):
        distributed.init_distributed("cuda:2")
    with pytest.raises(UserError, match="not a device"):
        distributed.init_distributed("gpu0")


# ---- items 4 and 11: the losses under bf16 --------------------------------------------------------
def test_heatmap_focal_is_finite_for_a_confident_bf16_heatmap():
    from rctad.model.perception_loss import heatmap_focal
    gt = torch.zeros(1, 2, 8, 8)
    gt[0, 0, 3, 3] = 1.0
    logits = torch.full((1, 2, 8, 8), -12.0)
    logits[0, 0, 3, 3] = 12.0                         # sigmoid rounds to 1.0 in bf16
    with torch.autocast("cpu", dtype=torch.bfloat16):
        loss = heatmap_focal(logits.bfloat16(), gt)
    assert torch.isfinite(loss) and loss.dtype == torch.float32


def _floats_to(out: dict, src, dst) -> dict:
    return {k: v.to(dst) if torch.is_tensor(v) and v.dtype == src else v for k, v in out.items()}


def test_losses_of_bf16_predictions_equal_the_fp32_losses_of_the_same_values():
    """Every term computed in fp32 from the predictions and fp32 GT: bf16 predictions give exactly the
    loss of the same (bf16-rounded) values in fp32, even with GT far from the ego (old code cast GT box
    centres and polylines to the prediction dtype: 0.125-0.25 m steps beyond 16 m)."""
    cfg = tiny_cfg()
    torch.manual_seed(0)
    model = build_model(cfg).train()
    state = model.init_state(2)
    batch = frame_batch(cfg, b=2, t=1)
    for t in batch["targets"]:
        t["boxes"][0, :2] = torch.tensor([21.37, -17.91])       # far away (inside the 24 m BEV square)
        t["map_points"][..., 0] += 0.013
    with torch.no_grad():
        out, _ = model(batch, state)
    half = _floats_to(out, torch.float32, torch.bfloat16)
    ref = model.loss(_floats_to(half, torch.bfloat16, torch.float32), batch, stage=2)
    got = model.loss(half, batch, stage=2)
    for k in ref:
        assert torch.isfinite(got[k]) and got[k].dtype == torch.float32, k
        assert torch.equal(got[k], ref[k]), f"{k}: {float(got[k])} != {float(ref[k])}"


def test_cue_heads_run_in_fp32_under_autocast():
    """RCA's cue heads in training (autocast) compute what calibration and evaluation (fp32) compute."""
    cfg = tiny_cfg()
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    bev = torch.randn(1, cfg.model.embed, *cfg.data.bev_hw)
    ref = model.cue_heads(bev)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        got = model.cue_heads(bev)
    for k in ref:
        assert got[k].dtype == torch.float32 and torch.equal(got[k], ref[k]), k


# ---- item 9: precise BN under SyncBatchNorm measures each rank's own frames ---------------------
def test_sync_batchnorm_is_rank_local_during_the_precise_bn_pass(monkeypatch):
    import torch.distributed as dist
    from rctad.train.precise_bn import local_statistics

    made = []
    monkeypatch.setattr(dist, "new_group", lambda ranks: made.append(tuple(ranks)) or f"group{ranks[0]}")
    model = torch.nn.SyncBatchNorm.convert_sync_batchnorm(
        torch.nn.Sequential(torch.nn.BatchNorm2d(3), torch.nn.Sequential(torch.nn.BatchNorm1d(4))))
    syncs = [m for m in model.modules() if isinstance(m, torch.nn.SyncBatchNorm)]
    assert len(syncs) == 2 and all(m.process_group is None for m in syncs)
    with local_statistics(model, rank=1, world=3):
        assert made == [(0,), (1,), (2,)], "every rank creates every one-rank group, in one order"
        assert [m.process_group for m in syncs] == ["group1", "group1"]
    assert all(m.process_group is None for m in syncs)
    with local_statistics(model, rank=0, world=1):
        assert len(made) == 3


# ---- under torchrun rank 0 alone checks the output folder (the others would see its lock) --------
def test_ranks_other_than_0_leave_the_output_checks_to_rank_0(tmp_path, monkeypatch):
    import os
    from rctad.errors import UserError
    from rctad.evaluation.request import EvalRequest
    from rctad.evaluation.runner import check_request
    from rctad.train.loop import train
    from rctad.utils.rundir import check_train_target

    out = tmp_path / "run"
    out.mkdir()
    (tmp_path / ".run.lock").write_text(str(os.getppid()))     # held by a live process: rank 0 of this run
    req = EvalRequest(checkpoint=tmp_path / "c.pt", out=out)
    monkeypatch.setenv("RANK", "0")
    for check in (lambda: check_request(req), lambda: train(tiny_cfg(), out, show_progress=False)):
        with pytest.raises(UserError, match="being written by another rctad process"):
            check()
    monkeypatch.setenv("RANK", "1")
    check_request(req)
    check_train_target(out, resume=False, overwrite=False, writer=distributed.launched_as_main())
    with pytest.raises(UserError, match="pass one of them"):               # the arguments: on every rank
        check_train_target(out, resume=True, overwrite=True, writer=False)
