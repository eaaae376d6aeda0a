"""The reacting world's rules on hand-built roads: IDM car following, yielding, passing a standing
obstacle or waiting behind it, line of sight, the event labels and the hard-frame rule."""
from __future__ import annotations

import numpy as np
import pytest

from rctad.errors import UserError
from rctad.synth.drive import STANDOFF, Obstacle, Vehicle, drive
from rctad.synth.frenet import footprint_bounds, project
from rctad.synth.idm import IDMParams, idm_acceleration
from rctad.synth.paths import straight

ROAD = straight([0.0, 0.0], [400.0, 0.0])
N = 40                                     # key frames, 20 s
T = np.arange(N) * 0.5


def box_track(x: np.ndarray, y: np.ndarray, wl=(1.9, 4.5)) -> np.ndarray:
    poses = np.stack([x, y, np.zeros_like(x)], 1)
    return footprint_bounds(ROAD, poses, wl)


def car(**kw) -> Vehicle:
    base = dict(path=ROAD, s0=0.0, v0=10.0, cruise=10.0, front=2.25, back=-2.25, half_width=0.95)
    return Vehicle(**{**base, **kw})


def test_idm_formula_by_hand():
    p = IDMParams()
    # free road at half the desired speed: a_max (1 - 0.5^4)
    assert idm_acceleration(5.0, 10.0, None, 0.0, p) == pytest.approx(1.5 * (1 - 0.0625))
    # standing 10 m behind a standing leader: s* = s_0 = 2.5 -> a = 1.5 (1 - 0 - 0.0625)
    assert idm_acceleration(0.0, 10.0, 10.0, 0.0, p) == pytest.approx(1.5 * (1 - 0.0625))
    # 8 m/s closing at 8 m/s with 20 m gap: s* = 2.5 + 12 + 64 / (2 sqrt(3)) = 32.98 m
    s_star = 2.5 + 12.0 + 64.0 / (2 * np.sqrt(3.0))
    assert idm_acceleration(8.0, 10.0, 20.0, 8.0, p) == pytest.approx(1.5 * ((1 - 0.8 ** 4) - (s_star / 20.0) ** 2))
    assert idm_acceleration(8.0, 10.0, 5.0, 8.0, p) == -6.0                  # clamped
    assert idm_acceleration(3.0, 10.0, -0.1, 0.0, p) == -6.0


def test_projection_signs_and_far_points():
    s, l = project(ROAD, np.array([[10.0, 2.0], [20.0, -1.0], [30.0, 50.0]]))
    assert s[:2] == pytest.approx([10.0, 20.0]) and l[:2] == pytest.approx([2.0, -1.0])
    assert np.isinf(l[2])


def test_a_stopping_lead_makes_the_follower_stop_behind_it_at_the_minimum_gap():
    x_lead = np.minimum(30.0 + 8.0 * T, 30.0 + 8.0 * 4.0)          # drives 4 s, then stands (abrupt)
    lead = Obstacle(1, box_track(x_lead, np.zeros(N)), np.gradient(x_lead, 0.5))
    out = drive(car(v0=8.0), [lead], N)
    gap = x_lead[-1] - 2.25 - (out.s[-1] + 2.25)
    assert out.v[-1] < 0.05 and gap == pytest.approx(IDMParams().min_gap, abs=0.4)
    assert np.all(out.s + 2.25 < x_lead - 2.25)                      # never touches it
    assert out.cause[-1] == 1 and out.pull[-1] > 0.5


def test_a_crossing_pedestrian_makes_the_ego_yield_and_go_on():
    y = np.clip(-6.0 + 1.4 * (T - 3.0), -6.0, 6.0)                   # walks across x = 60 from t = 3 s
    ped = Obstacle(2, box_track(np.full(N, 60.0), y, (0.6, 0.6)), np.zeros(N), margin=1.5)
    out = drive(car(v0=9.0, cruise=9.0), [ped], N)
    in_lane = np.abs(y) < 0.95 + 0.3 + 1.0
    front = out.s + 2.25
    assert np.all(front[in_lane] < 60.0 - 0.3)                       # never reaches it while it is in the lane
    assert out.v.min() < 2.0 and out.v[-1] > 5.0                      # slowed down, then went on
    assert (out.cause[in_lane] == 2).any()


def _standing(x0: float, y0: float = 0.0, index: int = 3) -> Obstacle:
    return Obstacle(index, box_track(np.full(N, x0), np.full(N, y0)), np.zeros(N), standing=True)


def test_a_standing_obstacle_is_passed_when_the_next_lane_is_clear():
    ego = car(v0=8.0, cruise=8.0, lane_offset=3.5, lane_ends=(400.0,))
    out = drive(ego, [_standing(80.0)], N)
    assert out.d.max() == pytest.approx(3.5, abs=1e-6)              # moved out fully ...
    assert abs(out.d[-1]) < 1e-6 and out.s[-1] > 120                 # ... came back and drove on
    assert (out.passing == 3).any()


def test_a_standing_obstacle_is_waited_behind_while_the_next_lane_is_taken():
    ego = car(v0=8.0, cruise=8.0, lane_offset=3.5, lane_ends=(400.0,))
    x_side = 40.0 + 0.0 * T                                          # a car standing in the next lane beside it
    side = Obstacle(4, box_track(x_side + 40.0, np.full(N, 3.5)), np.zeros(N))
    out = drive(ego, [_standing(80.0), side], N)
    assert np.all(out.d == 0.0)
    gap = 80.0 - 2.25 - (out.s[-1] + 2.25)
    assert out.v[-1] < 0.05 and gap == pytest.approx(IDMParams().min_gap + STANDOFF, abs=0.5)


def test_a_hidden_actor_is_not_seen():
    from rctad.synth.ego import SENSE_RANGE, line_of_sight
    from rctad.synth.world import Building, World
    world = World("test-hidden", (100.0, 100.0), 0.0, [], [],
                  buildings=[Building(np.array([20.0, 0.0]), (10.0, 4.0), 0.0, 10.0, 0)])
    seen = line_of_sight(world, np.array([0.0, 0.0]), np.array([[40.0, 0.0], [0.0, 30.0], [SENSE_RANGE + 1, 40.0]]))
    assert seen.tolist() == [False, True, False]


def make_record(token, future, history=None, history_mask=None):
    from rctad.data.records import Boxes, SampleRecord
    return SampleRecord(
        token=token, scene_token="s", scene_name="scene-0001", index_in_scene=0, timestamp=0,
        location="boston-seaport", cam_paths=[""] * 6, intrinsics=np.zeros((6, 3, 3)),
        cam_to_ego=np.tile(np.eye(4), (6, 1, 1)), image_hw=(8, 8), ego_to_global=np.eye(4),
        boxes=Boxes.empty(), agent_future=np.zeros((0, 12, 2)), agent_future_mask=np.zeros((0, 12), bool),
        ego_future=np.asarray(future, float), ego_future_mask=np.ones(len(future), bool),
        ego_history=np.zeros((3, 2)) if history is None else np.asarray(history, float),
        ego_history_mask=np.zeros(3, bool) if history_mask is None else np.asarray(history_mask),
        command=2, future_boxes=[Boxes.empty() for _ in future])


def test_hard_frames_rule_by_hand():
    from rctad.evaluation.subsets import HARD_L2_3S, check_subset_name, constant_acceleration_plan, hard_frames
    steady = np.array([[-6.0, 0.0], [-4.0, 0.0], [-2.0, 0.0]])        # 2 m per half second, no acceleration
    # the history ends half a second ago; the current frame (0, 0) is implicit: displacements 2.5, then 2.0
    slowing = np.array([[-7.0, 0.0], [-4.5, 0.0], [-2.0, 0.0]])
    # constant acceleration by hand: 2.0 - 0.5 j per step, then 0 (it never reverses)
    assert constant_acceleration_plan(slowing)[:, 0].tolist() == [1.5, 2.5, 3.0, 3.0, 3.0, 3.0]
    cruise = np.stack([np.arange(1, 7) * 2.0, np.zeros(6)], 1)        # keeps 2 m per step
    line = lambda xs: np.stack([np.asarray(xs, float), np.zeros(6)], 1)  # noqa: E731
    ones = np.ones(3, bool)
    recs = [make_record("cruise", cruise, history=steady, history_mask=ones),          # both right
            make_record("slowing-on", line([1.5, 2.5, 3.0, 3.0, 3.0, 3.0]), history=slowing, history_mask=ones),
            # goes on at 2 m per step after slowing: constant velocity lands at 12, constant acceleration at 3
            make_record("speeds-up", line([2.0, 4.0, 6.0, 8.0, 10.0, 12.0 - HARD_L2_3S + 0.1]), history=slowing,
                        history_mask=ones),                                             # cv within the threshold
            make_record("stops-short", line([2.0, 3.0, 3.0 + HARD_L2_3S + 0.1, 0, 0, 0][:3] + [6.2, 6.2, 6.2]),
                        history=slowing, history_mask=ones),
            make_record("nopast", cruise)]
    # stops-short ends at 6.2 m: 5.8 m from constant velocity (12) and 3.2 m from constant acceleration (3)
    assert hard_frames(recs) == {"stops-short"}
    assert hard_frames(recs, threshold=3.3) == set()
    assert check_subset_name("all") is None and check_subset_name("event:yield") == "event:yield"
    for bad in ("hardest", "event:teleport", ""):
        with pytest.raises(UserError):
            check_subset_name(bad)


def test_an_event_table_that_is_not_the_dataroots_is_refused(tmp_path):
    import json
    from rctad.evaluation.subsets import frame_subset
    from rctad.synth.event_table import read_event_table
    v = tmp_path / "v1.0-mini"
    v.mkdir()
    (v / "sample.json").write_text(json.dumps([{"token": "a"}, {"token": "b"}]))
    assert read_event_table(tmp_path, "v1.0-mini") is None
    with pytest.raises(UserError, match="needs the event table"):
        frame_subset("event:yield", [], tmp_path, "v1.0-mini")
    (v / "rctad_events.json").write_text(json.dumps([{"sample_token": "a", "event": "yield"},
                                                     {"sample_token": "zzz", "event": "free"}]))
    with pytest.raises(UserError, match="does not match the dataroot"):
        read_event_table(tmp_path, "v1.0-mini")
    (v / "rctad_events.json").write_text("[{\"sample_token\": \"a\"}]")
    with pytest.raises(UserError, match="is not a list of rows"):
        read_event_table(tmp_path, "v1.0-mini")
    (v / "rctad_events.json").write_text(json.dumps([{"sample_token": "a", "event": "yield"},
                                                     {"sample_token": "b", "event": "free"}]))
    assert [r["event"] for r in read_event_table(tmp_path, "v1.0-mini")] == ["yield", "free"]


def test_an_unknown_subset_is_one_line_exit_2_before_any_work(tmp_path):
    import subprocess
    import sys
    out = tmp_path / "m.json"
    r = subprocess.run([sys.executable, "-m", "rctad", "score", str(tmp_path), "--subset", "hardest", "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "unknown --subset 'hardest'" in r.stderr, r.stderr
    assert not out.exists()
