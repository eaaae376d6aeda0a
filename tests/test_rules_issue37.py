"""Rules no test pinned before issue 37 (found by changing one rule at a time), each against a value
computed by hand from its reference's definition."""
import hashlib
import json
import zlib

import numpy as np
import pytest


def test_nuscenes_c_ce_is_our_error_over_the_published_baselines_error():
    """RoboBEV (docs/RESULTS.md, after Hendrycks & Dietterich): CE = (1 - NDS_model) / (1 - NDS_DETR3D),
    in percent, NDS averaged over the levels run. DETR3D's published Fog NDS: easy 0.4047, mid 0.3922,
    hard 0.3767 (clean 0.4224). Ours 0.5 at mid: CE = 100 * 0.5 / 0.6078 = 82.264 %, RR = 100 * 0.5 / 0.6."""
    from rctad.evaluation.nuscenes_c import against_published
    runs = {"clean": {"metrics": {"detection": {"NDS": 0.6}}},
            "Fog-mid": {"corruption": {"type": "Fog", "level": "mid", "severity": 4},
                        "metrics": {"detection": {"NDS": 0.5}}}}
    row = against_published(runs)["per_corruption"]["Fog"]
    assert row["CE_percent"] == pytest.approx(100 * 0.5 / (1 - 0.3922), abs=1e-9)   # 82.2639 (inverted: 121.56)
    assert row["CE_percent"] == pytest.approx(82.2639, abs=1e-4)
    assert row["RR_percent"] == pytest.approx(100 * 0.5 / 0.6, abs=1e-9)


def test_sparsedrive_miss_is_taken_at_the_worst_step_not_the_final_one():
    """SparseDrive `motion/motion_utils.py` (read, not copied): miss when, for the best mode, the largest
    displacement over the horizon exceeds 2 m. A mode that ends on the GT but strays 3 m at step 2 is a
    miss (a final-step rule would call it a hit); minADE = (0 + 3 + 0) / 3 = 1, minFDE = 0."""
    from rctad.evaluation.protocols.motion_sparsedrive import prediction_metrics
    gt = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])                      # (S=3, 2)
    pred = np.array([[[1.0, 0.0], [2.0, 3.0], [3.0, 0.0], [9.0, 9.0]]])      # (K=1, T=4, 2)
    assert prediction_metrics(gt, pred) == pytest.approx((1.0, 0.0, 1.0))
    near = pred.copy()
    near[0, 1] = [2.0, 1.5]                                                  # worst step 1.5 m: no miss
    assert prediction_metrics(gt, near) == pytest.approx((0.5, 0.0, 0.0))


def _write_root(root, written_at: str):
    (root / "v1.0-x").mkdir(parents=True)
    (root / "v1.0-x" / "scene.json").write_text('[{"token": "s"}]')
    (root / "rctad_synth.json").write_text(json.dumps({"seed": 0, "written_at": written_at}))
    (root / "v1.0-x" / "rctad_synth.json").write_text(json.dumps({"written_at": written_at}))


def test_two_writes_of_the_same_seed_have_one_fingerprint_the_marker_left_out(tmp_path):
    """rctad/data/fingerprint.py: sha256 over "relative path NUL sha256(bytes) LF" of each file, sorted,
    the synthetic set's marker (which records the writing time) left out. Two writes that differ only in
    their markers' time give the same fingerprint, equal to the one computed by hand over scene.json."""
    from rctad.data.fingerprint import dataroot_fingerprint
    _write_root(tmp_path / "a", "2026-01-01T00:00:00")
    _write_root(tmp_path / "b", "2026-01-02T09:30:00")
    a = dataroot_fingerprint(tmp_path / "a", "v1.0-x", "tables")
    b = dataroot_fingerprint(tmp_path / "b", "v1.0-x", "tables")
    table = hashlib.sha256(b'[{"token": "s"}]').hexdigest()
    by_hand = hashlib.sha256(f"v1.0-x/scene.json\0{table}\n".encode()).hexdigest()
    assert a == b == {"scope": "tables", "files": 1, "sha256": by_hand}


def test_a_ramps_severity_is_rounded_half_up():
    """rctad/corruptions/schedule.py (module docstring: "rounded half up"): ramp:2:3 over 3 frames is
    2, 2.5 -> 3, 3 (half-to-even would give 2 at the middle); ramp:4:1 over 3 frames is 4, 2.5 -> 3, 1."""
    from rctad.corruptions.schedule import SeverityRule
    assert [SeverityRule(2, 3).at(f, 3) for f in range(3)] == [2, 3, 3]
    assert [SeverityRule(4, 1).at(f, 3) for f in range(3)] == [4, 3, 1]
    assert [SeverityRule(1, 5).at(f, 9) for f in range(9)] == [1, 2, 2, 3, 3, 4, 4, 5, 5]   # 1.5 -> 2, 2.5 -> 3, ...


def test_a_bursts_phase_is_drawn_from_the_whole_period():
    """bursts:L:M draws each scene's phase uniformly from [0, M) with the frames' stream of the seed
    (`SeedSequence([1, seed, crc32(scene), 0, 0])`, one `integers(M)`); recomputed here from that
    definition for 40 scenes, and every phase 0..M-1 occurs (a smaller range would miss M-1)."""
    from rctad.corruptions.schedule import FrameRule
    rule, every = FrameRule.parse("bursts:1:4"), 4
    seen = set()
    for k in range(40):
        scene = f"scene-{k:04d}"
        rng = np.random.default_rng(np.random.SeedSequence([1, 7, zlib.crc32(scene.encode()) & 0xFFFFFFFF, 0, 0]))
        phase = int(rng.integers(every))
        chosen = [f for f in range(8) if rule.selects(7, scene, f, 8)]
        assert chosen == [phase, phase + every], scene
        seen.add(phase)
    assert seen == set(range(every))
