"""BEV-Planner's curb collision rate (rctad/evaluation/protocols/curb.py): the raster, the turned ego
cells, the GT rule and the any-step-up-to-t reduction, on hand-placed boundaries."""
import numpy as np
import pytest

from rctad.evaluation.protocols import curb

STRAIGHT = np.stack([2.0 * np.arange(1, 7), np.zeros(6)], axis=1)   # 4 m/s along x


def test_ego_cells_are_the_box_cells_ahead_of_the_origin():
    cells = curb.ego_cells() * curb.DX   # metres
    assert len(cells) == 41 * 18
    assert cells[:, 0].min() > curb.EGO_OFFSET - curb.EGO_LENGTH / 2 - 0.1
    assert cells[:, 0].max() < curb.EGO_OFFSET + curb.EGO_LENGTH / 2 + 0.1
    assert np.abs(cells[:, 1]).max() < curb.EGO_WIDTH / 2 + 0.1


def test_a_plan_that_drives_through_a_boundary_collides_while_its_box_covers_it():
    across = curb.boundary_raster([np.array([[10.0, -20.0], [10.0, 20.0]])])
    # box x range: waypoint + 1.486 -+ 2.042 m; it covers x = 10 at the waypoints 8 m and 10 m
    assert curb.collides(STRAIGHT, across).tolist() == [False, False, False, True, True, False]


def test_a_plan_that_brushes_a_curb_collides_and_one_clear_of_it_does_not():
    curb_line = curb.boundary_raster([np.array([[-20.0, 1.5], [40.0, 1.5]])])
    assert not curb.collides(STRAIGHT, curb_line).any()                 # left side at y = 0.925
    assert curb.collides(STRAIGHT + [0.0, 0.6], curb_line).all()         # left side at y = 1.525


def test_rate_counts_a_frame_once_from_its_first_collision_and_skips_gt_collisions():
    across = curb.boundary_raster([np.array([[10.0, -20.0], [10.0, 20.0]])])
    stop = np.zeros((6, 2))
    assert curb.frame_rates(STRAIGHT, stop, across) == {"1s": False, "2s": True, "3s": True}
    assert curb.frame_rates(STRAIGHT, STRAIGHT, across) == {"1s": False, "2s": False, "3s": False}


def test_the_heading_is_the_chord_from_the_previous_point_and_zero_below_1_m():
    turn = np.array([[2.0, 0.0], [2.0, 2.0], [2.0, 2.5], [0.0, 2.5], [0.0, 2.5], [0.0, 2.5]])
    assert curb.chord_headings(turn) == pytest.approx([0.0, np.pi / 2, 0.0, np.pi, 0.0, 0.0])


def test_gt_plans_never_hit_a_curb_on_the_synthetic_world(small_dataroot):
    from rctad.data.build import load_records
    recs = load_records(small_dataroot, "v1.0-mini", "synth_val") + load_records(small_dataroot, "v1.0-mini", "synth_train")
    gt = {r.token: np.asarray(r.ego_future, float)[:6] for r in recs}
    block = curb.evaluate(recs, gt, small_dataroot)
    assert block["num_samples"] >= 6 and block["curb_collision"] == {"1s": 0.0, "2s": 0.0, "3s": 0.0, "avg": 0.0}
    shifted = {t: p + [0.0, 8.0] for t, p in gt.items()}   # 8 m to the left: over the road's edge
    assert curb.evaluate(recs, shifted, small_dataroot)["curb_collision"]["3s"] > 0.0
