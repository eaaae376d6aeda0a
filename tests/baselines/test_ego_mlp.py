"""The ego-status MLP baseline: its features from the past poses, determinism by seed, and a run
directory whose Table I row says that ego status was used."""
import json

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


def test_a_baseline_run_is_one_unit_refused_over_an_old_run_unless_overwrite(tmp_path, handmade_dataroot, monkeypatch):
    """As `rctad eval` / `ablate`: staged (rctad.evaluation.conditions), an existing run refused before any
    work with the same words unless --overwrite, which replaces it as a whole; a failure keeps the old run."""
    from rctad.baselines import run as baseline_run
    from rctad.baselines.run import BaselineRequest, run_ego_mlp
    from rctad.errors import UserError
    out = tmp_path / "ego"
    out.mkdir()
    (out / "notes.txt").write_text("an earlier run")
    req = BaselineRequest(out=out, dataroot=str(handmade_dataroot), version=V, train_split="hand_train",
                          split="hand_val", steps=20)
    monkeypatch.setattr(ego_mlp, "fit", lambda *a, **k: pytest.fail("fitted before the refusal"))
    with pytest.raises(UserError, match=f"--out '{out}' already holds a run; pass --overwrite to replace it as a whole"):
        run_ego_mlp(req)
    monkeypatch.undo()
    monkeypatch.setattr(baseline_run, "_run_ego_mlp", lambda r, folder: (folder / "half").write_text("x") and 1 / 0)
    with pytest.raises(ZeroDivisionError):
        run_ego_mlp(BaselineRequest(**{**req.__dict__, "overwrite": True}))
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
    monkeypatch.undo()
    m = run_ego_mlp(BaselineRequest(**{**req.__dict__, "overwrite": True}))
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "predictions"]
    assert json.loads((out / "metrics.json").read_text()) == m and m["run"]["name"] == "ego"
    assert [p.name for p in tmp_path.iterdir()] == ["ego"]   # no staging folder, no lock left


def test_the_baseline_cli_takes_the_first_free_default_folder_and_refuses_an_old_run(tmp_path, handmade_dataroot,
                                                                                       monkeypatch, capsys):
    """Without --out the first free runs/ego_mlp[-N] (as eval and ablate); an existing --out without
    --overwrite is one line, exit 2, the old run untouched."""
    import sys
    from rctad.cli import app as cli_app

    def cli(*args):
        monkeypatch.setattr(sys, "argv", ["rctad", "baseline", "ego-mlp", "--dataroot", str(handmade_dataroot),
                                          "--version", V, "--train-split", "hand_train", "--split", "hand_val",
                                          "--steps", "5", *args])
        with pytest.raises(SystemExit) as stop:
            cli_app.main()
        return stop.value.code, capsys.readouterr()

    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs" / "ego_mlp").mkdir(parents=True)
    (tmp_path / "runs" / "ego_mlp" / "metrics.json").write_text("{}")
    code, std = cli()
    assert code == 0, std.err
    assert "run directory: runs/ego_mlp-2" in std.out and (tmp_path / "runs" / "ego_mlp-2" / "metrics.json").is_file()
    assert (tmp_path / "runs" / "ego_mlp" / "metrics.json").read_text() == "{}"
    code, std = cli("--out", "runs/ego_mlp")
    assert code == 2 and std.err.strip().count("\n") == 0 and "Traceback" not in std.err
    assert "--out 'runs/ego_mlp' already holds a run; pass --overwrite" in std.err
    assert (tmp_path / "runs" / "ego_mlp" / "metrics.json").read_text() == "{}"
