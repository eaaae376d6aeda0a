"""Ablation variants: Table IX's alpha sweep keeps the simplex, switches map to config keys."""
import pytest

from rctad.ablation import alpha_sweep, perturb_alphas, tau_sweep, no_filo, no_rca
from rctad.config import build_config
from rctad.errors import UserError


def test_alpha_sweep_keeps_sum_one_and_moves_only_the_named_alpha():
    variants = alpha_sweep()
    assert [v.name for v in variants] == ["alpha1_minus", "alpha1_plus", "alpha2_minus", "alpha2_plus", "alpha_default"]
    for v in variants:
        alphas = v.overrides["rca.alphas"]
        assert abs(sum(alphas) - 1.0) < 1e-6
        build_config("tiny", overrides={"rca.alphas": alphas})  # accepted by the config validator
    assert variants[0].overrides["rca.alphas"][0] == pytest.approx(0.15)
    assert variants[3].overrides["rca.alphas"][1] == pytest.approx(0.40)


def test_perturb_rescales_others_proportionally():
    new = perturb_alphas((0.25, 0.30, 0.15, 0.20, 0.10), 1, -0.10)
    # the other four keep their ratios: 0.25 : 0.15 : 0.20 : 0.10
    assert new[0] / new[2] == pytest.approx(0.25 / 0.15, rel=1e-4)
    assert new[3] / new[4] == pytest.approx(2.0, rel=1e-4)


def test_tau_and_switch_variants():
    assert [v.overrides["rca.tau"] for v in tau_sweep([0.65, 0.75, 0.85])] == [0.65, 0.75, 0.85]
    with pytest.raises(UserError):
        tau_sweep([1.5])
    assert no_filo().overrides == {"rca.filo": False}
    assert no_rca().overrides == {"rca.enabled": False}


def test_the_alpha_sweep_moves_around_the_checkpoints_fitted_weights(small_checkpoint, tmp_path):
    from rctad.ablation.request import around_checkpoint_alphas
    from rctad.runtime.checkpoint import atomic_save, load_checkpoint
    ckpt = load_checkpoint(small_checkpoint)
    ckpt["config"]["rca"]["alphas"] = [0.0, 0.0, 0.55, 0.0, 0.45]
    path = atomic_save(ckpt, tmp_path / "fitted.pt")
    rows = around_checkpoint_alphas([no_filo(), *alpha_sweep()], path)
    names = [v.name for v in rows]
    assert names == ["no_filo", "alpha1_plus", "alpha2_plus", "alpha_default"]   # -0.10 from 0 is left out
    assert rows[-1].overrides["rca.alphas"] == (0.0, 0.0, 0.55, 0.0, 0.45)
    assert sum(rows[1].overrides["rca.alphas"]) == pytest.approx(1.0)
