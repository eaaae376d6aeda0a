"""The ego-status MLP baseline: its features from the past poses, determinism by seed, and a run
directory whose Table I row says that ego status was used."""
import numpy as np
import pytest

from conftest import HANDMADE_VERSION as V
from rctad.baselines import ego_mlp
from rctad.data.build import load_records


@pytest.fixture(scope="module")
def records(handmade_dataroot):
    return load_records(handmade_dataroot, V, "hand_all", use_cache=False)


def test_features_difference_the_past_positions(records):
    rec = next(r for r in records if np.asarray(r.ego_history_mask).all())
    f = ego_mlp.features(rec)
    hist = np.asarray(rec.ego_history)
    v_now, v_prev = (0 - hist[2]) / 0.5, (hist[2] - hist[1]) / 0.5
    assert f.shape == (18,)
    assert f[9:11] == pytest.approx(v_now) and f[11:13] == pytest.approx(v_prev)
    assert f[13:15] == pytest.approx((v_now - v_prev) / 0.5)
    first = next(r for r in records if not np.asarray(r.ego_history_mask).any())
    assert ego_mlp.features(first)[:15] == pytest.approx(np.zeros(15))  # no past: no motion features


def test_fit_is_deterministic_and_learns(records):
    a = ego_mlp.predict(ego_mlp.fit(records, steps=150, seed=3, lr=1e-2), records)
    b = ego_mlp.predict(ego_mlp.fit(records, steps=150, seed=3, lr=1e-2), records)
    assert all(np.array_equal(a[t], b[t]) for t in a)
    full = [r for r in records if np.asarray(r.ego_future_mask).all()]
    err = np.mean([np.abs(a[r.token] - r.ego_future).mean() for r in full])
    zero = np.mean([np.abs(r.ego_future).mean() for r in full])
    assert err < 0.5 * zero  # it learned more than "stand still"


def test_run_directory_is_labelled_ego_status(tmp_path, handmade_dataroot):
    from rctad.baselines.run import BaselineRequest, run_ego_mlp
    from rctad.reports.runs import load_runs
    from rctad.reports.table_planning import EGO_STATUS, planning_table
    m = run_ego_mlp(BaselineRequest(out=tmp_path / "ego", dataroot=str(handmade_dataroot), version=V,
                                    train_split="hand_train", split="hand_val", steps=50))
    assert m["planning"]["ego_status_input"] is True and m["protocols"]["planning"]["vad"]["num_samples"] > 0
    table = planning_table(load_runs([tmp_path / "ego"]).runs)
    mlp = table[~table["Method"].str.endswith("constant-velocity baseline")]
    assert set(mlp[EGO_STATUS]) == {"yes"} and mlp["Protocol"].iloc[0].startswith("VAD")
