"""Closed loop (`rctad drive`): the expert against the baselines on the safety-critical scenarios, the
NeuroNCAP score, the reference impact speed, refusals, and a run directory's determinism."""
import json
import sys

import numpy as np
import pytest

from rctad.closedloop.episode import build_episode
from rctad.closedloop.expert import ExpertPlanner
from rctad.closedloop.loop import drive_episode
from rctad.closedloop.planners import ConstantVelocityPlanner
from rctad.closedloop.scenarios import ScenarioSpec, load_scenarios
from rctad.closedloop.scores import episode_scores, ncap_score, reference_impact_speed
from rctad.errors import UserError

STATIONARY = ScenarioSpec("straight-stationary", "stationary", "boston-seaport", actor={"cls": "car"},
                          jitter={"longitudinal": 2.0, "lateral": 0.3}, seeds=1)


def run_cli(monkeypatch, capsys, *args):
    from rctad.cli import app as cli_app
    monkeypatch.setattr(sys, "argv", ["rctad", *map(str, args)])
    with pytest.raises(SystemExit) as stop:
        cli_app.main()
    return stop.value.code, capsys.readouterr().err


def test_straight_road_stationary_car_constant_velocity_crashes_the_expert_stops():
    ep = build_episode(STATIONARY, 0)
    assert ep.route.path.curvature(np.linspace(1, 60, 30)).max() < 0.02            # a straight road
    cv = episode_scores(ep, drive_episode(ep, ConstantVelocityPlanner()))
    assert cv["collision"] and cv["ncap_score"] == 0.0                             # full speed into it: v_i = v_r
    assert cv["impact_speed"] == pytest.approx(STATIONARY.ego_speed, abs=0.05)
    stop = drive_episode(ep, ExpertPlanner(evade=False))                          # the world's driver alone
    row = episode_scores(ep, stop)
    assert not row["collision"] and row["ncap_score"] == 5.0
    assert stop.states[-1].v < 0.1                                                 # it stopped behind the car
    passed = episode_scores(ep, drive_episode(ep, ExpertPlanner()))               # with evasion it passes
    assert passed["ncap_score"] == 5.0 and passed["route_progress"] > 0.95 and passed["dac"]


def test_expert_scores_5_on_every_safety_critical_scenario():
    specs = load_scenarios("neuroncap")
    assert {s.type for s in specs} == {"stationary", "frontal", "side"}
    for spec in specs:
        for seed in range(spec.seeds):
            ep = build_episode(spec, seed)
            row = episode_scores(ep, drive_episode(ep, ExpertPlanner()))
            assert row["ncap_score"] == 5.0, (ep.name, row)
            assert row["reference_collides"], ep.name          # the unreacting log does hit the actor


def test_constant_velocity_crashes_on_every_type():
    for spec in load_scenarios("neuroncap"):
        ep = build_episode(spec, 0)
        assert episode_scores(ep, drive_episode(ep, ConstantVelocityPlanner()))["collision"], spec.name


def test_ncap_score_by_hand():
    assert ncap_score(None, 8.0) == 5.0
    assert ncap_score(4.0, 8.0) == pytest.approx(2.0)           # 4 * (1 - 4 / 8)
    assert ncap_score(2.0, 8.0) == pytest.approx(3.0)
    assert ncap_score(9.0, 8.0) == 0.0                          # clamped at 0


def test_reference_impact_speed_is_the_relative_speed_of_the_unreacting_log():
    spec = {s.name: s for s in load_scenarios("neuroncap")}
    v_stat, hit = reference_impact_speed(build_episode(spec["stationary-boston"], 0))
    assert hit and v_stat == pytest.approx(8.0, abs=0.05)                            # standing actor
    v_front, hit = reference_impact_speed(build_episode(spec["frontal-boston"], 0))
    assert hit and v_front == pytest.approx(8.0 + 6.0, abs=0.1)                      # head-on
    v_side, hit = reference_impact_speed(build_episode(spec["side-boston"], 0))
    assert hit and 8.0 < v_side < 14.0                                               # about sqrt(8^2 + 7^2)


def test_jitter_moves_the_actor_per_seed():
    spec = next(s for s in load_scenarios("neuroncap") if s.type == "stationary")
    a, b = (build_episode(spec, seed).actors[0].poses[0] for seed in (0, 1))
    assert np.linalg.norm(a[:2] - b[:2]) > 0.05
    assert np.allclose(build_episode(spec, 0).actors[0].poses, build_episode(spec, 0).actors[0].poses)


def _file(tmp_path, **actor):
    path = tmp_path / "mine.json"
    path.write_text(json.dumps({"scenarios": [{"name": "mine", "type": "stationary", "location": "boston-seaport",
                                               "actor": {"cls": "car", **actor}, "seeds": 1}]}))
    return path


def test_refusals_are_one_line_exit_2_and_write_nothing(tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    code, err = run_cli(monkeypatch, capsys, "drive", "--expert", "--only", "nosuch", "--out", out)
    assert code == 2 and err.count("\n") == 1 and "unknown scenario 'nosuch'" in err
    code, err = run_cli(monkeypatch, capsys, "drive", "--expert", "--scenarios", _file(tmp_path, lateral=40.0),
                        "--out", out)
    assert code == 2 and err.count("\n") == 1 and "drivable area" in err, err
    code, err = run_cli(monkeypatch, capsys, "drive", "--expert", "--scenarios", "nosuch", "--out", out)
    assert code == 2 and "unknown scenario set" in err
    code, err = run_cli(monkeypatch, capsys, "drive", "--baseline", "constant-velocity", "--corrupt", "camera_crash",
                        "--out", out)
    assert code == 2 and "reads none" in err
    code, err = run_cli(monkeypatch, capsys, "drive", "--expert", "--baseline", "ego-mlp", "--out", out)
    assert code == 2 and "exactly one" in err
    code, err = run_cli(monkeypatch, capsys, "drive", "--expert", "--rca", "off", "--out", out)
    assert code == 2 and "routing" in err
    code, err = run_cli(monkeypatch, capsys, "drive", "--baseline", "ego-mlp", "--out", out)
    assert code == 2 and "--dataroot" in err
    assert not out.exists() and not any(p.name.startswith(".run") for p in tmp_path.iterdir())


def test_an_actor_off_the_map_is_refused(tmp_path):
    from rctad.closedloop.scenarios import load_scenarios as load
    spec = load(str(_file(tmp_path, lateral=40.0)))[0]
    with pytest.raises(UserError, match="drivable area"):
        build_episode(spec, 0)
    build_episode(load(str(_file(tmp_path, lateral=1.0)))[0], 0)      # still on the road: accepted
    spec = load(str(_file(tmp_path)))[0]
    with pytest.raises(UserError, match="not on the boston-seaport map"):
        build_episode(ScenarioSpec(**{**spec.__dict__, "lane": 10 ** 6}), 0)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"scenarios": [{"name": "x", "type": "diagonal", "location": "boston-seaport"}]}))
    with pytest.raises(UserError, match="unknown scenario type 'diagonal'"):
        load(str(bad))


def test_run_directory_is_the_same_bytes_twice(tmp_path):
    from rctad.closedloop.run import DriveRequest, run_drive
    files = {}
    for name in ("a", "b"):
        req = DriveRequest(planner="constant-velocity", out=tmp_path / name, only="stationary,side", seeds=1)
        summary = run_drive(req, announce=None)
        files[name] = {p.relative_to(tmp_path / name): p.read_bytes()
                       for p in sorted((tmp_path / name).rglob("*")) if p.is_file() and p.name != "timing.json"}
    assert files["a"] == files["b"] and len(files["a"]) == 7                 # config, episodes, summary, 4 traces
    assert summary["per_type"]["stationary"]["collision_rate"] == 1.0 and summary["not_in_paper"]


def test_report_turns_drive_runs_into_the_closed_loop_table(tmp_path):
    from rctad.closedloop.run import DriveRequest, run_drive
    from rctad.reports.markdown import write_report
    runs = tmp_path / "runs"
    for planner in ("expert", "constant-velocity"):
        run_drive(DriveRequest(planner=planner, out=runs / planner, only="stationary", seeds=1), announce=None)
    text = write_report([runs], tmp_path / "report.md").read_text()
    section = text[text.index("## Closed loop (not in the paper)"):]
    assert "| expert | expert | clean | stationary | 2 | 5.00 | 0.0 |" in section             # two maps, 1 seed
    assert "| constant-velocity | constant-velocity | clean | stationary | 2 | 0.00 | 100.0 |" in section
    assert (tmp_path / "report_figures" / "closed_loop_stationary.png").is_file()
