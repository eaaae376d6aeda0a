"""Config: presets, TOML round trip, overrides, clear errors for unknown keys and presets."""
import pytest

from rctad.config import ConfigError, build_config, config_from_dict, load_toml, apply_dict, to_toml, Config, parse_sets


def test_presets_follow_design_table():
    tiny, t, l = (build_config(p) for p in ("tiny", "t", "l"))
    assert (tiny.model.backbone_depth, tiny.data.image_hw, tiny.data.bev_hw, tiny.model.embed) == (18, (128, 352), (50, 50), 128)
    assert (t.model.backbone_depth, t.data.image_hw, t.data.bev_hw, t.model.embed) == (50, (256, 704), (100, 100), 256)
    assert (l.model.backbone_depth, l.data.image_hw, l.data.bev_hw) == (101, (512, 1408), (200, 200))
    assert tiny.rca.tau == 0.85 and tiny.rca.alphas == (0.25, 0.30, 0.15, 0.20, 0.10) and tiny.rca.capacity == 6


def test_overrides_are_typed():
    cfg = build_config("tiny", overrides=parse_sets(["rca.tau=0.75", "rca.filo=false", "data.image_hw=64,176", "rca.alphas=0.2,0.3,0.2,0.2,0.1"]))
    assert cfg.rca.tau == 0.75 and cfg.rca.filo is False and cfg.data.image_hw == (64, 176)
    assert abs(sum(cfg.rca.alphas) - 1) < 1e-9


@pytest.mark.parametrize("bad, needle", [
    (["rca.taux=1"], "unknown config key 'rca.taux'"),
    (["nosuch.key=1"], "unknown config section 'nosuch'"),
    (["rca.tau"], "must look like key=value"),
    (["rca.tau=abc"], "needs a value like"),
    (["rca.alphas=0.5,0.5,0.5,0.5,0.5"], "summing to 1"),
    (["loss.seg_pos_weight=1,2"], "6 positive weights, one per class"),
    (["loss.seg_pos_weight=1,1,1,1,1,0"], "6 positive weights, one per class"),
    (["loss.seg_pos_weight=1,1,1,1,1,nan"], "must be a finite number"),
])
def test_bad_overrides_name_the_problem(bad, needle):
    with pytest.raises(ConfigError, match=needle):
        build_config("tiny", overrides=parse_sets(bad))


def test_unknown_preset():
    with pytest.raises(ConfigError, match="valid: tiny, tiny-synth, tiny-synth-planner, t, l"):
        build_config("base")


def test_toml_round_trip(tmp_path):
    cfg = build_config("t", overrides=parse_sets(["rca.tau=0.65", "model.pretrained=/x/y.pth"]))
    path = tmp_path / "c.toml"
    path.write_text(to_toml(cfg))
    again = Config(preset="t")
    apply_dict(again, load_toml(path))
    assert again == cfg
    assert config_from_dict(cfg.to_dict()) == cfg


def test_stored_config_without_a_newer_key_keeps_the_behaviour_it_was_trained_with():
    stored = build_config("tiny").to_dict()
    assert config_from_dict(stored).planner.gnn_residual is True
    del stored["planner"]["gnn_residual"]          # a checkpoint written before the Eq. 10 residual
    assert config_from_dict(stored).planner.gnn_residual is False
    del stored["loss"]["seg_pos_weight"]           # written before the key: its default is the old loss
    assert config_from_dict(stored).loss.seg_pos_weight == (1.0,) * 6


def test_toml_of_another_preset_is_refused(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(to_toml(build_config("t")))
    with pytest.raises(ConfigError, match="pass --preset t"):
        build_config("tiny", toml_path=path)


def test_with_overrides_is_typed_and_leaves_the_original_alone():
    cfg = build_config("tiny")
    other = cfg.with_overrides({"rca.tau": 0.75, "data.bev_hw": [20, 20], "rca.filo": False})
    assert (other.rca.tau, other.data.bev_hw, other.rca.filo) == (0.75, (20, 20), False)
    assert (cfg.rca.tau, cfg.data.bev_hw, cfg.rca.filo) == (0.85, (50, 50), True)
    with pytest.raises(ConfigError, match="rca.tau must lie in"):
        cfg.with_overrides({"rca.tau": 2.0})


def test_key_value_strings_are_parsed_at_the_edge_only():
    assert parse_sets(["rca.tau=0.5", "rca.tau=0.6", "data.dataroot=/a=b"]) == {"rca.tau": "0.6", "data.dataroot": "/a=b"}
    with pytest.raises(TypeError, match="parse_sets"):
        build_config("tiny", overrides=["rca.tau=0.75"])


def test_a_stored_config_with_the_decode_keys_under_model_loads_them_under_decode():
    from rctad.config import Config, config_from_dict
    old = Config().to_dict()
    old.pop("decode")
    old["model"]["det_nms_radii"] = [4.0]
    old["model"]["seg_thresholds"] = [0.4]
    cfg = config_from_dict(old)                       # a checkpoint written before the [decode] section
    assert cfg.decode.det_nms_radii == (4.0,) and cfg.decode.seg_thresholds == (0.4,)


def test_a_config_toml_of_an_older_run_loads_its_decode_keys(tmp_path):
    from rctad.config import build_config
    path = tmp_path / "config.toml"
    path.write_text('preset = "tiny"\n[model]\ndet_nms_radii = [2.0]\n')
    assert build_config("tiny", toml_path=path).decode.det_nms_radii == (2.0,)
