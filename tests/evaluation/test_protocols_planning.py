"""Planning protocols (vad, uniad, sparsedrive) on hand-made scenes whose expected values are derived by
hand from each reference's rules (docs/protocols.md): an incomplete future, a rotated ego, a
GT-colliding frame, the grids' cells and orientation, the lidar lever arm."""
import numpy as np
import pytest

from rctad.errors import UserError
from rctad.evaluation.protocols import parse_protocols, raster, sparsedrive, uniad, vad
from rctad.evaluation.protocols.common import ego_plan_to_lidar
from rctad.evaluation.protocols.driver import PlanEntry
from rctad.evaluation.protocols.scene import Annotation, ProtocolSample, ProtocolScene, ego_future_in_lidar
from rctad.geometry import make_transform, yaw_to_quat


def pose(x, y, yaw=0.0):
    return make_transform(yaw_to_quat(yaw), [x, y, 0.0])


def car(instance, x, y, yaw=np.pi / 2, wl=(1.9, 4.5), name="car", category_index=16):
    """A car annotation (global frame = lidar frame of sample 0 here), length along yaw."""
    return Annotation(instance, "vehicle.car", category_index, name, 10, 0, np.array([x, y, 0.0]),
                      np.array([wl[0], wl[1], 1.5]), yaw)


def straight_scene(n=7, anns=None):
    """The lidar moves 2 m per sample along global +y (= lidar +y, forward)."""
    anns = anns or {}
    return ProtocolScene([ProtocolSample(f"s{k}", pose(0.0, 2.0 * k), anns.get(k, [])) for k in range(n)])


def lidar_plans(scene, offset=(1.0, 0.0), only=None):
    """GT future (lidar frame) + offset for every sample (masked steps get junk: they must not count)."""
    out = {}
    for k, s in enumerate(scene.samples):
        if only is not None and k not in only:
            continue
        gt, mask = ego_future_in_lidar(scene, k)
        out[s.token] = PlanEntry(np.where(mask[:, None], gt + offset, 9.0), "lidar")
    return out


def test_incomplete_future_uniad_keeps_masked_steps_in_the_denominator():
    scene = straight_scene()
    plans = lidar_plans(scene)
    u = uniad.evaluate({"a": scene}, plans)
    # sample k has 6 - k valid steps; step s is valid in 7 - s of the 7 samples, each with 1 m error
    assert u.num_samples == 7 and u.num_skipped == 0
    assert u.l2 == pytest.approx([(7 - s) / 7 for s in range(1, 7)])
    d = u.to_dict()
    assert d["L2"] == pytest.approx({"1s": 5 / 7, "2s": 3 / 7, "3s": 1 / 7, "avg": 3 / 7})
    for mod in (vad, sparsedrive):  # only sample 0 has a full future: the others are skipped
        r = mod.evaluate({"a": scene}, plans).to_dict()
        assert r["num_samples"] == 1 and r["num_skipped"] == 6
        assert r["L2"] == pytest.approx({"1s": 1.0, "2s": 1.0, "3s": 1.0, "avg": 1.0})


def test_no_complete_sample_gives_none_not_zero():
    scene = straight_scene(n=3)
    r = vad.evaluate({"a": scene}, lidar_plans(scene)).to_dict()
    assert r["num_samples"] == 0 and r["L2"]["1s"] is None
    assert uniad.evaluate({"a": scene}, lidar_plans(scene)).to_dict()["L2"]["1s"] == pytest.approx(1 / 3)


def test_rotated_ego_future_is_expressed_in_the_current_lidar_frame():
    # the lidar of sample 0 faces global +y (yaw 90 deg); the next origins lie 2 m apart along global +y
    scene = ProtocolScene([ProtocolSample(f"s{k}", pose(0.0, 2.0 * k, np.pi / 2)) for k in range(3)])
    gt, mask = ego_future_in_lidar(scene, 0, steps=6)
    assert mask.tolist() == [True, True, False, False, False, False]
    assert gt[:2] == pytest.approx(np.array([[2.0, 0.0], [4.0, 0.0]]))  # straight ahead is lidar +x here


def test_ego_plan_to_lidar_adds_the_lever_arm_along_the_plan_heading():
    # nuScenes-like rig: lidar 0.943 m ahead of the rear axle, turned -90 deg (lidar x right, y forward)
    l2e = make_transform(yaw_to_quat(-np.pi / 2), [0.943, 0.0, 1.84])
    straight = np.stack([2.0 * np.arange(1, 7), np.zeros(6)], axis=1)
    assert ego_plan_to_lidar(straight, l2e) == pytest.approx(np.stack([np.zeros(6), 2.0 * np.arange(1, 7)], 1))
    theta = 0.1 * np.arange(1, 7)  # a left arc of radius 10 m, heading theta
    arc = np.stack([10 * np.sin(theta), 10 * (1 - np.cos(theta))], axis=1)
    heading = theta.copy()
    heading[-1] -= 0.05  # the last step's yaw is the backward chord: half a step behind the tangent
    origin = arc + 0.943 * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    expected = np.stack([-origin[:, 1], origin[:, 0] - 0.943], axis=1)  # ego -> lidar: x' = -y, y' = x - 0.943
    assert ego_plan_to_lidar(arc, l2e) == pytest.approx(expected, abs=1e-9)


def test_ego_cells_are_the_32_cells_of_the_reference():
    cells = raster.ego_cells()
    assert len(cells) == 32  # "(n_future, 32, 2)" in both references
    assert sorted(set(cells[:, 0])) == list(range(97, 105)) and sorted(set(cells[:, 1])) == list(range(98, 102))


@pytest.mark.parametrize("orientation", ["uniad", "vad"])
def test_grid_orientation_ahead_is_ahead(orientation):
    grid = np.zeros((2, raster.SIZE, raster.SIZE))
    raster.fill_box(grid[0], raster.box_corners((0.0, 10.0), 4.5, 1.9, np.pi / 2), orientation)
    raster.fill_box(grid[1], raster.box_corners((0.0, 10.0), 4.5, 1.9, np.pi / 2), orientation)
    hits = raster.ego_collides(np.array([[0.0, 10.0], [0.0, -10.0]]), grid, orientation)
    assert hits.tolist() == [True, False]


def colliding_scene():
    """Instance A sits on the GT path at step 3 (GT collides there), instance B where the plan swerves at
    step 5; both are also annotated in sample 0 (far off the path) so that VAD's agents carry them."""
    return straight_scene(anns={0: [car("A", 8.0, 20.0), car("B", -8.0, 20.0)],
                                3: [car("A", 0.0, 6.0)], 5: [car("B", 4.0, 10.0)]})


def swerving_plan(scene):
    gt, _ = ego_future_in_lidar(scene, 0)
    plan = gt.copy()
    plan[4] = [4.0, 10.0]  # step 5
    return {"s0": PlanEntry(plan, "lidar")}


@pytest.mark.parametrize("mod", [vad, uniad, sparsedrive])
def test_gt_colliding_step_is_not_a_predicted_collision(mod):
    scene = colliding_scene()
    r = mod.evaluate({"a": scene}, swerving_plan(scene))
    assert r.num_samples == 1
    assert r.collision == pytest.approx([0, 0, 0, 0, 100.0, 0])  # step 3 collides for the GT too: not counted
    d = r.to_dict()
    if mod is uniad:  # value at step 2t: step 5 is between the reported horizons
        assert d["collision"] == pytest.approx({"1s": 0, "2s": 0, "3s": 0, "avg": 0})
    else:  # mean of steps 1..2t
        assert d["collision"] == pytest.approx({"1s": 0, "2s": 0, "3s": 100 / 6, "avg": 100 / 18})


def test_vad_collision_classes_follow_the_category_table_position():
    # position 1 in a 23-entry category.json is human.pedestrian.adult: outside VAD's {2..8} / {14..23}
    scene = straight_scene(anns={0: [car("B", -8.0, 20.0, category_index=1)], 5: [car("B", 4.0, 10.0)]})
    assert vad.evaluate({"a": scene}, swerving_plan(scene)).collision == pytest.approx(np.zeros(6))
    assert sparsedrive.evaluate({"a": scene}, swerving_plan(scene)).collision[4] == pytest.approx(100.0)


def test_sparsedrive_counts_every_category_uniad_only_vehicles():
    dog = Annotation("D", "animal", 0, None, 5, 0, np.array([4.0, 10.0, 0.0]), np.array([1.9, 4.5, 1.0]), np.pi / 2)
    scene = straight_scene(anns={5: [dog]})
    assert sparsedrive.evaluate({"a": scene}, swerving_plan(scene)).collision[4] == pytest.approx(100.0)
    assert uniad.evaluate({"a": scene}, swerving_plan(scene)).collision[4] == pytest.approx(0.0)


def test_sparsedrive_static_plan_faces_lidar_forward():
    assert sparsedrive.get_yaw(np.zeros((6, 2)) + [0.1, 0.1]) == pytest.approx(np.full(6, np.pi / 2))


def test_parse_protocols():
    assert parse_protocols("vad,uniad") == ("vad", "uniad")
    assert parse_protocols(None) == ("vad",)
    assert "rctad" in parse_protocols("all")
    with pytest.raises(UserError, match="unknown protocol 'stp4'"):
        parse_protocols("vad,stp4")
