"""The pdm-open protocol (NAVSIM v1.1's PDM score, docs/protocols.md): each rule pinned by a hand-computed
case on a hand-made world, the GT plan's NC = DAC = 1 on the synthetic world, and agreement with a
second, independent implementation (tests/_pdm_reference.py) on random plans."""
import shutil

import numpy as np
import pytest
from shapely.geometry import box as rect

import _pdm_reference as reference
from rctad.data.build import load_records
from rctad.errors import UserError
from rctad.evaluation.planning import trajectory_yaw
from rctad.evaluation.protocols import parse_protocols, pdm_comfort, pdm_open, pdm_rules, pdm_sim, pdm_world
from rctad.evaluation.protocols.driver import PlanEntry
from rctad.evaluation.protocols.scene import load_scenes

V = "v1.0-mini"
FRONT = pdm_rules.REAR_AXLE_TO_CENTER + pdm_rules.EGO_HALF_LENGTH   # rear axle -> front bumper, 3.485 m


def states(xs, v, ys=None):
    """(1, T, 11) straight states along +x at rear-axle positions xs, speed v."""
    out = np.zeros((1, len(xs), pdm_sim.STATE_SIZE))
    out[0, :, pdm_sim.X] = xs
    out[0, :, pdm_sim.Y] = 0.0 if ys is None else ys
    out[0, :, pdm_sim.VX] = v
    return out


def world_of(objects, steps, drivable=(-50, -3, 80, 3)):
    """A straight road (one lane = the drivable strip) and objects: (token, is_agent, speed, [x(t)], y, length)."""
    tokens, polys = [[] for _ in range(steps)], [[] for _ in range(steps)]
    tracks = {}
    for token, agent, speed, xs, y, length in objects:
        tracks[token] = pdm_rules.Track(agent, speed, 0.0)
        for t in range(steps):
            tokens[t].append(token)
            polys[t].append(rect(xs[t] - length / 2, y - 0.9, xs[t] + length / 2, y + 0.9))
    road = rect(*drivable)
    return pdm_rules.World(tokens, polys, tracks, drivable=[road], lanes=[road])


def nc_of(st, world):
    coords = pdm_rules.ego_coords(st)
    return pdm_rules.no_at_fault_collision(st, coords, pdm_rules.ego_areas(coords, world), world)[0]


def test_a_plan_that_clips_a_stationary_car_scores_nc_0_and_a_cone_0_5():
    ego = states(np.arange(6) * 1.0, 10.0)  # front bumper reaches 5 + 3.485 m
    car_rear = FRONT + 4.0                   # touched from step 4 on
    for agent, expected in ((True, 0.0), (False, 0.5)):
        w = world_of([("obj", agent, 0.0, [car_rear + 2.25] * 6, 0.0, 4.5)], 6)
        assert nc_of(ego, w) == expected
    w = world_of([("car", True, 0.0, [car_rear + 2.25 + 2.0] * 6, 0.0, 4.5)], 6)  # 1 m short of it
    assert nc_of(ego, w) == 1.0


def test_rear_end_at_fault_when_the_ego_runs_into_a_slower_car_not_when_hit_from_behind():
    t = np.arange(6) * 0.1
    ego = states(10.0 * t, 10.0)
    ahead = FRONT + 0.5 + 2.25               # a moving car 0.5 m ahead, 2 m/s: the ego's front closes in
    w = world_of([("lead", True, 2.0, list(ahead + 2.0 * t), 0.0, 4.5)], 6)
    assert pdm_rules.collision_type(ego[0, 5], pdm_rules.polygons_of(pdm_rules.ego_coords(ego))[0, 5],
                                    w.tracks["lead"], w.polygons[5][0]) == "active_front"
    assert nc_of(ego, w) == 0.0
    slow = states(2.0 * t, 2.0)              # a car from behind at 10 m/s runs into the ego's rear
    rear = -pdm_rules.EGO_HALF_LENGTH + pdm_rules.REAR_AXLE_TO_CENTER - 2.25 - 0.5
    w = world_of([("follower", True, 10.0, list(rear + 10.0 * t), 0.0, 4.5)], 6)
    assert nc_of(slow, w) == 1.0


def test_a_lateral_collision_is_at_fault_only_off_the_lane_structure():
    ego = states(np.zeros(3), 5.0)
    side = [pdm_rules.REAR_AXLE_TO_CENTER - 1.0] * 3  # a moving car alongside, overlapping the left side only
    inside = world_of([("side", True, 5.0, side, 1.8, 4.5)], 3, drivable=(-50, -3, 80, 6))
    assert nc_of(ego, inside) == 1.0          # in one lane, lateral: not at fault
    outside = world_of([("side", True, 5.0, side, 1.8, 4.5)], 3, drivable=(-50, -0.5, 80, 6))
    assert nc_of(ego, outside) == 0.0          # off the drivable area, lateral: at fault


def test_leaving_the_drivable_area_for_one_step_fails_dac():
    w = world_of([], 6)
    ys = np.zeros(6)
    ok = pdm_rules.ego_areas(pdm_rules.ego_coords(states(np.arange(6.0), 5.0, ys)), w)
    assert pdm_rules.drivable_area_compliance(ok)[0] == 1.0
    ys[3] = 3.0 - pdm_rules.EGO_HALF_WIDTH + 0.01  # one step with the left corners 1 cm past the edge
    out = pdm_rules.ego_areas(pdm_rules.ego_coords(states(np.arange(6.0), 5.0, ys)), w)
    assert out[1].tolist() == [[False, False, False, True, False, False]]
    assert pdm_rules.drivable_area_compliance(out)[0] == 0.0


def test_ttc_fails_for_a_stationary_car_within_0_9_s_ahead_and_ignores_one_behind():
    ego = states([0.0], 10.0)                     # 10 m/s: the box is projected 0, 3, 6, 9 m ahead
    for gap, expected in ((8.0, 0.0), (9.5, 1.0)):
        w = world_of([("car", True, 0.0, [FRONT + gap + 2.25] * 10, 0.0, 4.5)], 10)
        coords = pdm_rules.ego_coords(ego)
        assert pdm_rules.time_to_collision(ego, coords, pdm_rules.ego_areas(coords, w), w, 0.1)[0] == expected
    behind = world_of([("car", True, 0.0, [-8.0] * 10, 0.0, 4.5)], 10)
    coords = pdm_rules.ego_coords(states([0.0], -10.0))  # reversing into it: behind, in one lane: ignored
    assert pdm_rules.time_to_collision(states([0.0], -10.0), coords, pdm_rules.ego_areas(coords, behind),
                                       behind, 0.1)[0] == 1.0


def test_comfort_bounds_are_strict_at_their_edges():
    def lon(a):
        st = np.zeros((1, 31, pdm_sim.STATE_SIZE))
        st[..., pdm_sim.AX] = a
        return pdm_comfort.comfort_tests(st, 0.1)["lon_acceleration"][0]
    assert lon(2.3999) and not lon(2.40) and lon(-4.0499) and not lon(-4.05)

    def yaw_rate(r):
        st = np.zeros((1, 31, pdm_sim.STATE_SIZE))
        st[..., pdm_sim.HEADING] = r * np.arange(31) * 0.1
        return pdm_comfort.comfort_tests(st, 0.1)["yaw_rate"][0]
    assert yaw_rate(0.9499) and not yaw_rate(0.95) and not yaw_rate(-0.95)


def test_ego_progress_normalisation_and_pdms_weights():
    assert pdm_rules.ego_progress(np.array([20.0, 10.0]), np.ones(2)).tolist() == [1.0, 0.5]
    assert pdm_rules.ego_progress(np.array([4.0, 3.0]), np.ones(2)).tolist() == [1.0, 1.0]   # best <= 5 m
    assert pdm_rules.ego_progress(np.array([4.0, 3.0]), np.array([1.0, 0.0])).tolist() == [1.0, 0.0]
    assert pdm_rules.ego_progress(np.array([20.0, 30.0]), np.array([1.0, 0.5])).tolist() == [1.0, 0.75]
    assert pdm_rules.pdm_score(1.0, 1.0, 0.0, 0.5, 1.0) == pytest.approx((0 + 2.5 + 2) / 12)
    assert pdm_rules.pdm_score(0.5, 1.0, 1.0, 1.0, 1.0) == pytest.approx(0.5)


def test_the_rollout_follows_a_straight_constant_speed_plan_exactly():
    plan = np.stack([10.0 * 0.5 * np.arange(1, 7), np.zeros(6)], axis=1)
    init = np.zeros(pdm_sim.STATE_SIZE)
    init[pdm_sim.VX] = 10.0
    st = pdm_open.rollout(plan[None], init)[0]
    assert st.shape == (31, 11)
    assert st[::5, :2] == pytest.approx(np.concatenate([[[0, 0]], plan]), abs=1e-6)


@pytest.fixture(scope="module")
def synth(small_dataroot):
    recs = load_records(small_dataroot, V, "synth_val") + load_records(small_dataroot, V, "synth_train")
    return recs, load_scenes(recs, small_dataroot, V)


def test_gt_plans_score_nc_and_dac_1_on_the_synthetic_world(synth, small_dataroot):
    recs, scenes = synth
    plans = {r.token: PlanEntry(np.asarray(r.ego_future, float)[:6]) for r in recs}
    block = pdm_open.evaluate(recs, scenes, plans, small_dataroot)
    assert block["num_samples"] >= 6 and block["num_skipped"] + block["num_samples"] == len(recs)
    assert all(r["NC"] == 1.0 and r["DAC"] == 1.0 for r in block["per_frame"])
    assert block["gt_plan"]["NC"] == 1.0 and block["gt_plan"]["DAC"] == 1.0
    assert block["baseline_cv"]["PDMS"] is not None
    one = next(iter(plans))
    sub = pdm_open.evaluate(recs, scenes, plans, small_dataroot, tokens={r["sample_token"] for r in block["per_frame"][:2]})
    assert sub["num_samples"] == 2 and one is not None


def _random_plans(rng, gt, n):
    t = 0.5 * np.arange(1, 7)
    out = []
    for i in range(n):
        curv, lat = rng.uniform(-0.15, 0.15), rng.uniform(-1.5, 1.5)
        s = rng.uniform(0, 15) * t if i % 2 else np.linalg.norm(gt, axis=1) * rng.uniform(0, 1.6)
        x, y = (np.sin(curv * s) / curv, (1 - np.cos(curv * s)) / curv) if abs(curv) > 1e-6 else (s, 0 * s)
        out.append(np.stack([x, y + lat * t], axis=1) + rng.normal(0, 0.2, (6, 2)))
    return out


def test_agrees_with_an_independent_implementation_on_random_plans(synth, small_dataroot):
    recs, scenes = synth
    rng = np.random.default_rng(7)
    by_token = {s.token: (sc, k) for sc in scenes.values() for k, s in enumerate(sc.samples)}
    seen = {m: set() for m in pdm_open.METRICS}
    count = 0
    for rec in recs:
        if not np.asarray(rec.ego_future_mask, bool).all():
            continue
        scene, k = by_token[rec.token]
        world = pdm_world.add_map(pdm_world.agent_world(scene, k, rec.ego_to_global, 39), small_dataroot,
                                  rec.location, rec.ego_to_global)
        gt, init = np.asarray(rec.ego_future, float)[:6], pdm_world.initial_state(rec)
        line = pdm_open.centerline(gt)
        ref_gt = reference.rollout(gt, trajectory_yaw(gt), init[pdm_sim.VX], init[pdm_sim.AX])
        for plan in _random_plans(rng, gt, 30):
            ours = pdm_open.score_frame(plan, rec, world)
            roll = reference.rollout(plan, trajectory_yaw(plan), init[pdm_sim.VX], init[pdm_sim.AX])
            theirs = reference.score(roll, ref_gt, world, line)
            assert ours == pytest.approx(theirs, abs=1e-6), (rec.token, plan.tolist())
            for m in seen:
                seen[m].add(round(ours[m], 3))
            count += 1
    assert count >= 180
    assert all(len(v) > 1 for v in seen.values())  # every score took more than one value


def test_protocol_is_registered_and_a_dataroot_without_maps_is_refused(synth, small_dataroot, tmp_path):
    assert "pdm-open" in parse_protocols("vad,pdm-open")
    recs, scenes = synth
    bare = tmp_path / "bare_root"
    shutil.copytree(small_dataroot / V, bare / V)
    plans = {r.token: PlanEntry(np.asarray(r.ego_future, float)[:6]) for r in recs}
    with pytest.raises(UserError, match="map expansion"):
        pdm_open.evaluate(recs, scenes, plans, bare)


def test_rctad_score_pdm_open_from_saved_plans_and_refusals(synth, small_dataroot, tmp_path):
    """`rctad score --protocol pdm-open,bev-planner-curb` on saved plans; one line and exit 2 for a NaN
    plan, a short plan and a dataroot without map expansion."""
    import json
    import subprocess
    import sys
    recs, _ = synth
    val = [r for r in recs if r.scene_name in {x.scene_name for x in load_records(small_dataroot, V, "synth_val")}]
    rows = [{"sample_token": r.token, "plan": np.asarray(r.ego_future, float)[:6].tolist()} for r in val]

    def score(rows, root, name):
        d = tmp_path / name
        d.mkdir()
        (d / "planning.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        return subprocess.run([sys.executable, "-m", "rctad", "score", str(d), "--dataroot", str(root), "--version", V,
                               "--split", "synth_val", "--protocol", "pdm-open,bev-planner-curb", "--out",
                               str(d / "m.json")], capture_output=True, text=True, timeout=300)
    ok = score(rows, small_dataroot, "ok")
    assert ok.returncode == 0, ok.stderr[-2000:]
    m = json.loads((tmp_path / "ok" / "m.json").read_text())["protocols"]["planning"]
    assert m["pdm-open"]["NC"] == 1.0 and m["pdm-open"]["DAC"] == 1.0 and m["pdm-open"]["num_samples"] > 0
    assert m["bev-planner-curb"]["curb_collision"]["3s"] == 0.0
    bad_rows = [{**rows[0], "plan": [[float("nan"), 0.0]] * 6}] + rows[1:]
    short_rows = [{**rows[0], "plan": rows[0]["plan"][:5]}] + rows[1:]
    bare = tmp_path / "bare_root"
    shutil.copytree(small_dataroot, bare, ignore=shutil.ignore_patterns("expansion"))
    for name, (rws, root, message) in {"nan": (bad_rows, small_dataroot, "NaN"),
                                       "short": (short_rows, small_dataroot, "at least 6 items"),
                                       "nomaps": (rows, bare, "map expansion")}.items():
        res = score(rws, root, name)
        assert res.returncode == 2 and message in res.stderr, (name, res.stderr[-2000:])
        assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr
        assert not (tmp_path / name / "m.json").exists()
