"""Instance memory: persistent ids, new ids, ego-motion propagation, resets, one memory per stream."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from rctad.config import build_config
from rctad.geometry import make_transform, relative_pose, yaw_to_quat
from rctad.model.det_head import DetSegHead
from rctad.model.tracker import InstanceMemory, stack_motion_queries
from rctad.model.params import det_params, track_params

CFG = build_config("tiny", overrides={"model.embed": 8, "model.max_instances": 4})


def box(x, y, vx=0.0, vy=0.0, yaw=0.0):
    return torch.tensor([x, y, 0.5, 2.0, 4.5, 1.6, yaw, vx, vy])


def step(mem, boxes, scores, matched):
    feats = torch.randn(len(boxes), 8)
    return mem.update(torch.stack(boxes), torch.tensor(scores), feats, torch.tensor(matched)).tolist()


def test_object_keeps_its_id_and_a_new_object_gets_a_new_one():
    mem = InstanceMemory(track_params(CFG))
    assert step(mem, [box(10, 0, vx=2.0), box(30, 5)], [0.9, 0.1], [-1, -1]) == [0, -1]   # 0.1: too weak
    ego_forward = make_transform(yaw_to_quat(0.0), [1.0, 0.0, 0.0])
    mem.propagate(relative_pose(np.eye(4), ego_forward), dt=0.5)       # ego drove 1 m; object moved 1 m
    embeds, boxes = mem.motion_queries()
    assert embeds.shape == (1, 8) and torch.allclose(boxes[0, :2], torch.tensor([10.0, 0.0]), atol=1e-5)
    assert math.isclose(float(mem.scores[0]), 0.9 * CFG.model.track_score_decay, rel_tol=1e-6)
    # the track query (row 0) sees it again; a detection query duplicates it; a new car appears
    ids = step(mem, [box(10.2, 0), box(10.4, 0.3), box(-20, 5)], [0.8, 0.85, 0.7], [0, -1, -1])
    assert ids == [0, -1, 1]
    mem.propagate(np.eye(4), dt=0.5)
    assert step(mem, [box(10.3, 0), box(-20, 5)], [0.9, 0.6], [0, 1]) == [0, 1]


def test_unconfirmed_track_fades_out_and_ids_are_not_reused():
    mem = InstanceMemory(track_params(CFG))
    step(mem, [box(0, 0)], [0.9], [-1])
    lives = 0
    while len(mem):
        mem.propagate(np.eye(4), dt=0.5)
        step(mem, [box(50, 50)], [0.0], [-1])
        lives += 1
    # 0.9 * 0.6^k >= 0.15 for k = 0..3: the instance survives three missed frames
    assert lives == 4
    assert step(mem, [box(0, 0)], [0.9], [-1]) == [1]


def test_propagation_follows_ego_rotation_and_velocity():
    mem = InstanceMemory(track_params(CFG))
    step(mem, [box(10, 0, vx=1.0)], [0.9], [-1])
    turned = make_transform(yaw_to_quat(math.pi / 2), [0.0, 0.0, 0.0])   # the ego turned left in place
    mem.propagate(relative_pose(np.eye(4), turned), dt=1.0)
    _, b = mem.motion_queries()
    assert torch.allclose(b[0, :2], torch.tensor([0.0, -11.0]), atol=1e-5)
    assert math.isclose(float(b[0, 6]), -math.pi / 2, abs_tol=1e-5)
    assert torch.allclose(b[0, 7:9], torch.tensor([0.0, -1.0]), atol=1e-5)


def test_reset_at_scene_boundary():
    mem = InstanceMemory(track_params(CFG))
    first = step(mem, [box(10, 0), box(20, 0)], [0.9, 0.9], [-1, -1])
    mem.reset()
    assert len(mem) == 0 and mem.motion_queries()[0].shape == (0, 8)
    again = step(mem, [box(10, 0)], [0.9], [-1])
    assert again[0] >= 0 and again[0] not in first


def test_capacity_keeps_the_strongest():
    mem = InstanceMemory(track_params(CFG))
    step(mem, [box(10 * i, 0) for i in range(4)], [0.5, 0.6, 0.7, 0.8], [-1] * 4)
    ids = step(mem, [box(0, 40), box(0, -40)], [0.95, 0.4], [-1, -1])
    assert len(mem) == 4 and ids == [4, -1]
    assert sorted(mem.scores.tolist()) == pytest.approx([0.6, 0.7, 0.8, 0.95])  # the 0.5 one made room


def test_two_streams_never_share_a_memory():
    a, b = InstanceMemory(track_params(CFG)), InstanceMemory(track_params(CFG))
    step(a, [box(10, 0)], [0.9], [-1])
    assert len(b) == 0
    assert step(b, [box(-10, 0), box(5, 5)], [0.9, 0.9], [-1, -1]) == [0, 1]
    b.reset()
    assert len(a) == 1 and a.ids.tolist() == [0]
    embeds, boxes, mask = stack_motion_queries([a, b], capacity=4, dim=8)
    assert embeds.shape == (2, 4, 8) and boxes.shape == (2, 4, 9)
    assert mask.tolist() == [[True, False, False, False], [False] * 4]
    assert torch.allclose(boxes[0, 0, :2], torch.tensor([10.0, 0.0]))


def test_ids_persist_through_the_detection_head():
    """A track query fed back through DetSegHead returns its row in track_slot; update keeps its id."""
    cfg = build_config("tiny", overrides={"data.bev_hw": (16, 16), "model.num_queries": 12,
                                          "model.max_instances": 4, "model.embed": 32, "model.heads": 4})
    torch.manual_seed(0)
    head = DetSegHead(det_params(cfg)).eval()
    bev = torch.randn(1, 32, 16, 16)
    mem = InstanceMemory(track_params(cfg))
    mem.update(torch.stack([box(10, 2)]), torch.tensor([0.9]), torch.randn(1, 32), torch.tensor([-1]))
    mem.propagate(np.eye(4), dt=0.5)
    embeds, boxes, mask = stack_motion_queries([mem], cfg.model.max_instances, 32)
    with torch.no_grad():
        out = head(bev, embeds, mask, boxes)
    scores = out["det_logits"][0].sigmoid().max(-1).values
    scores[out["track_slot"][0] == 0] = 0.9          # the model is untrained: say the track is seen again
    ids = mem.update(out["det_boxes"][0], scores, out["query_feats"][0], out["track_slot"][0])
    row = int(torch.nonzero(out["track_slot"][0] == 0))
    assert ids[row] == 0 and (ids[out["track_slot"][0] > 0] == -1).all()
