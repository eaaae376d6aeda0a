"""`--severity` parsed once, against SEVERITIES."""
import pytest

from rctad.corruptions.base import SEVERITIES
from rctad.corruptions.request import parse_severities
from rctad.errors import UserError


def test_severity_forms():
    assert parse_severities("3") == (3,)
    assert parse_severities(" 1,3,5 ") == (1, 3, 5)
    assert parse_severities("ALL") == tuple(SEVERITIES)


@pytest.mark.parametrize("bad", ["0", "6", "x", "", "1,,9"])
def test_bad_severity_is_one_clear_error(bad):
    with pytest.raises(UserError, match=r"--severity must be 1\.\.5, a list like 1,3,5, or 'all'"):
        parse_severities(bad)


def test_the_parsed_level_travels_as_it_is_to_the_schedule_and_its_record():
    from rctad.evaluation.grid_spec import GridSpec
    spec = GridSpec(corrupt="fog:2,motion_blur", severities=parse_severities("1,5"), cameras="k:3")
    assert spec.conditions() == [("fog", 2), ("motion_blur", 1), ("motion_blur", 5)]
    for name, level in spec.conditions():
        schedule = spec.schedule(name, level, seed=7)
        assert schedule.severity.at(0, 10) == level and schedule.severity.at(9, 10) == level
        assert schedule.record() == {"type": name, "severity": level, "frames": "all", "cameras": "k:3", "seed": 7}


def test_a_ramp_given_to_eval_says_where_ramps_belong():
    with pytest.raises(UserError, match="rctad corrupt export"):
        parse_severities("ramp:1:5")


def test_nuscenes_c_levels_are_parsed_once_and_travel_as_one_level():
    from rctad.corruptions.nuscenes_c import NuScenesCLevel
    from rctad.corruptions.request import parse_levels
    from rctad.evaluation.grid_spec import condition_tag, grid_spec
    assert parse_levels("all") == ("easy", "mid", "hard") and parse_levels(" hard, easy ") == ("hard", "easy")
    spec = grid_spec("Fog:hard,Snow", "easy,mid")
    assert spec.conditions() == [("Fog", "hard"), ("Snow", "easy"), ("Snow", "mid")]
    level = spec.schedule("Fog", "hard", seed=7)
    assert level == NuScenesCLevel("Fog", "hard", 7)
    assert level.record() == {"type": "Fog", "severity": 5, "level": "hard", "seed": 7}   # RoboBEV's Fog hard = 5
    assert condition_tag("Fog", "hard") == "Fog-hard" and condition_tag("fog", 5) == "fog-s5"
    assert len(grid_spec("nuscenes-c", "all").conditions()) == 24
    assert grid_spec("nuscenes-c", None).levels == ("mid",) and grid_spec("fog", None).severities == (3,)


@pytest.mark.parametrize("corrupt, severity, needle", [
    ("Fog", "3", "--severity of a nuScenes-C type must be easy, mid, hard"),
    ("Fog", "ramp:1:5", "--severity of a nuScenes-C type"),
    ("fog", "mid", r"--severity must be 1\.\.5"),
    ("Fog,motion_blur", None, "do not mix nuScenes-C types"),
    ("Fog,Fogg", None, "unknown corruption 'Fogg'"),
])
def test_bad_nuscenes_c_requests_are_one_clear_error(corrupt, severity, needle):
    from rctad.evaluation.grid_spec import grid_spec
    with pytest.raises(UserError, match=needle):
        grid_spec(corrupt, severity)


def test_a_nuscenes_c_level_checks_itself():
    from rctad.corruptions.nuscenes_c import NuScenesCLevel
    for args, needle in ((("Fogg", "mid"), "unknown nuScenes-C type"), (("Fog", "3"), "severity '3' is not valid"),
                         (("Fog", "mid", -1), "seed must be")):
        with pytest.raises(UserError, match=needle):
            NuScenesCLevel(*args)


def test_ablate_reads_its_one_level_with_the_same_parser():
    """`rctad ablate --severity` is a string read by the reader of `rctad eval --severity`; one level only."""
    from rctad.ablation.request import corruption_for
    from rctad.corruptions.request import parse_severity
    assert parse_severity("3") == 3 and parse_severity(" 5 ") == 5 and parse_severity("1,") == 1
    for bad in ("1,3", "all", "0", "6", "x", "", "ramp:1:5"):
        with pytest.raises(UserError, match=r"--severity must be one level 1\.\.5 here; got"):
            parse_severity(bad)
    schedule = corruption_for("motion_blur", "4", "bursts:2:4", "all", seed=7)
    assert schedule.record() == {"type": "motion_blur", "severity": 4, "frames": "bursts:2:4", "cameras": "all", "seed": 7}
    assert corruption_for(None, "3", "all", "all") is None
    with pytest.raises(UserError, match="--severity must be one level"):   # refused even without --corrupt
        corruption_for(None, "9", "all", "all")


def test_ablate_cli_refuses_a_severity_list_in_one_line(tmp_path, monkeypatch, capsys):
    import sys
    from rctad.cli import app as cli_app
    monkeypatch.setattr(sys, "argv", ["rctad", "ablate", "--no-filo", "--corrupt", "motion_blur", "--severity", "1,3",
                                      "--out", str(tmp_path / "a"), "-c", str(tmp_path / "none.pt")])
    with pytest.raises(SystemExit) as stop:
        cli_app.main()
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.strip().count("\n") == 0 and "--severity must be one level 1..5" in err
    assert not (tmp_path / "a").exists()
