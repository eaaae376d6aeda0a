"""Robustness (RR, CE, AUROC of 1 - R_t) against hand-computed cases, and the runtime profiler (Table X)."""
import numpy as np
import pytest
import torch

from rctad.evaluation import robustness as R
from rctad.evaluation.runtime import count_parameters, profile


def test_rr_and_ce_for_a_higher_is_better_metric():
    grid = {"blur": {1: 0.5, 3: 0.3}, "noise": {1: 0.6}}
    base = {"blur": {1: 0.3, 3: 0.1}, "noise": {1: 0.2}}
    r = R.metric_robustness("NDS", 0.5, grid, base, baseline="runs/base").to_dict()
    assert r["per_corruption"]["blur"]["value"] == pytest.approx(0.4)
    assert r["per_corruption"]["blur"]["RR"] == pytest.approx(0.8)
    assert r["per_corruption"]["blur"]["CE"] == pytest.approx(0.6 / 0.8)
    assert r["per_corruption"]["noise"]["RR"] == pytest.approx(1.2)
    assert r["per_corruption"]["noise"]["CE"] == pytest.approx(0.4 / 0.8)
    assert r["mRR"] == pytest.approx(1.0) and r["mCE"] == pytest.approx((0.75 + 0.5) / 2)
    assert r["baseline"] == "runs/base"


def test_rr_and_ce_for_lower_is_better_metrics():
    r = R.metric_robustness("L2", 1.0, {"fog": {1: 2.0, 2: 2.0}}, {"fog": {1: 4.0}}).to_dict()
    assert r["per_corruption"]["fog"]["RR"] == pytest.approx(0.5)  # twice the error: half as resilient
    assert r["per_corruption"]["fog"]["CE"] == pytest.approx(0.5)  # half the baseline's error
    zero = R.metric_robustness("collision", 0.0, {"fog": {1: 0.0}}, {"fog": {1: 0.0}}).to_dict()
    assert zero["per_corruption"]["fog"]["RR"] is None and zero["mCE"] is None


def test_missing_baseline_gives_no_ce():
    r = R.metric_robustness("NDS", 0.5, {"fog": {1: 0.25}}).to_dict()
    assert r["per_corruption"]["fog"]["CE"] is None and r["mRR"] == pytest.approx(0.5)


def test_auroc_rank_based_with_ties_and_one_class():
    assert R.auroc([0.1, 0.2, 0.8, 0.9], [0, 0, 1, 1]) == 1.0
    assert R.auroc([0.9, 0.8, 0.2, 0.1], [0, 0, 1, 1]) == 0.0
    assert R.auroc([0.5, 0.5, 0.5], [0, 1, 1]) == 0.5
    # pairs (pos, neg): (0.4, 0.4) tie = .5, (0.4, 0.1) = 1, (0.9, *) = 1, 1 -> 3.5 / 4
    assert R.auroc([0.4, 0.9, 0.4, 0.1], [1, 1, 0, 0]) == pytest.approx(3.5 / 4)
    assert R.auroc([0.1, 0.2], [1, 1]) is None
    # low reliability flags corrupted frames
    assert R.reliability_auroc([0.9, 0.95, 0.3, 0.4], [False, False, True, True]) == 1.0


def test_summary_shape():
    s = R.robustness_summary({"NDS": (0.5, {"fog": {1: 0.4}}, None)}, baseline=None, aurocs={"fog": 0.7})
    assert s["metrics"]["NDS"]["mRR"] == pytest.approx(0.8) and s["auroc"] == {"fog": 0.7}


def test_runtime_profile_counts_params_flops_and_time():
    torch.manual_seed(0)
    model = torch.nn.Linear(64, 32)
    x = torch.randn(1, 64)
    res = profile(lambda: model(x), model, "cpu", warmup=1, iters=3).to_dict()
    assert count_parameters(model) == 64 * 32 + 32
    assert res["params_M"] == pytest.approx((64 * 32 + 32) / 1e6)
    assert res["GFLOPs"] == pytest.approx(2 * 64 * 32 / 1e9)  # one multiply-add = 2 FLOPs
    assert res["latency_ms"] > 0 and res["fps"] == pytest.approx(1000 / res["latency_ms"])
    assert res["peak_memory_GB"] > 0 and res["memory_kind"] == "cpu_peak_rss" and res["device"].startswith("cpu")
    with pytest.raises(ValueError):
        profile(lambda: model(x), model, "cpu", iters=0)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_runtime_profile_on_cuda():
    model = torch.nn.Linear(256, 256).cuda()
    x = torch.randn(1, 256, device="cuda")
    res = profile(lambda: model(x), model, "cuda", warmup=2, iters=5).to_dict()
    assert res["memory_kind"] == "cuda_max_allocated" and res["peak_memory_GB"] > 0
    assert res["device"].startswith("cuda")


def test_a_started_process_reports_its_own_peak_memory_not_its_parents():
    """Table X's CPU memory of a fresh `rctad bench` (the demo starts one): Linux's getrusage keeps the
    parent's RSS across fork + exec, so a child of a big process read as big as its parent."""
    import subprocess
    import sys
    big = bytearray(600 * 2**20)
    big[::4096] = b"\x01" * len(big[::4096])                  # touch every page: 600 MiB resident here
    code = "from rctad.evaluation.runtime import cpu_peak_rss_gb; print(cpu_peak_rss_gb())"
    child = float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)
    from rctad.evaluation.runtime import cpu_peak_rss_gb
    assert cpu_peak_rss_gb() > 0.55 and child < 0.45, (cpu_peak_rss_gb(), child)
