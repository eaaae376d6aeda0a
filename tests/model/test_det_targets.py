"""Detection targets, the perspective auxiliary and the decoder's dense prior (det_targets.py,
perspective_head.py, DetSegHead.dense_prior_*): small random tensors on the rig of test_perception.py."""
from __future__ import annotations

import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from test_perception import HW, random_batch, rig, tiny_cfg, track_inputs  # noqa: E402

from rctad.model.det_head import DetSegHead, encode_boxes  # noqa: E402
from rctad.model.perception import Perception  # noqa: E402
from rctad.model.params import det_params, model_params


def test_detection_loss_ignores_boxes_out_of_range_or_unseen():
    """det_targets.py: a box beyond the BEV square or with no lidar/radar point is not a target."""
    torch.manual_seed(0)
    cfg = tiny_cfg()
    model = Perception(model_params(cfg)).eval()
    batch = random_batch(cfg)
    for t in batch["targets"]:
        t["num_pts"] = torch.tensor([10, 5])
    with torch.no_grad():
        out = model(batch)
        a = model.loss(out, batch)
        far = torch.tensor([[cfg.data.bev_range + 20.0, 0.0, 0.5, 2.0, 4.5, 1.6, 0.0, 0.0, 0.0],
                            [6.0, 6.0, 0.5, 2.0, 4.5, 1.6, 0.0, 0.0, 0.0]])  # out of range; in range but unseen
        for t in batch["targets"]:
            t.update(boxes=torch.cat([t["boxes"], far]), labels=torch.cat([t["labels"], torch.tensor([0, 0])]),
                     vel_valid=torch.cat([t["vel_valid"], torch.tensor([True, True])]),
                     num_pts=torch.tensor([10, 5, 50, 0]))
        b = model.loss(out, batch)
        batch["targets"][0]["num_pts"] = torch.tensor([10, 5, 50, 3])        # now the second one is seen
        c = model.loss(out, batch)
    for k in ("det_cls", "det_box", "heatmap", "dense_box"):
        assert torch.allclose(a[k], b[k]), k
    assert not torch.allclose(a["heatmap"], c["heatmap"])


def test_perspective_targets_peak_where_the_centre_projects():
    """perspective_head.py: a box straight ahead of CAM_FRONT peaks at its projected cell; CAM_BACK has none."""
    from rctad.model.perspective_head import perspective_targets
    cfg = tiny_cfg()
    k, t = rig(1, HW)
    target = {"boxes": torch.tensor([[12.0, 0.0, 1.5, 2.0, 4.5, 1.6, 0.0, 0.0, 0.0]]), "labels": torch.tensor([3]),
              "num_pts": torch.tensor([5])}
    heat = perspective_targets([target], k, t, HW, (HW[0] // 8, HW[1] // 8), cfg.data.bev_range)
    assert heat.shape == (1, 6, 10, HW[0] // 8, HW[1] // 8)
    # CAM_FRONT at x=1, z=1.5 looking +x: the centre (12, 0, 1.5) projects to the principal point (w/2, h/2)
    assert (heat[0, 0] == 1).nonzero().tolist() == [[3, round((HW[0] / 2 - 0.5) / 8), round((HW[1] / 2 - 0.5) / 8)]]
    assert heat[0, 3].sum() == 0                                              # CAM_BACK cannot see it
    target["num_pts"] = torch.tensor([0])
    assert perspective_targets([target], k, t, HW, (HW[0] // 8, HW[1] // 8), cfg.data.bev_range).sum() == 0


def test_perspective_head_trains_only():
    torch.manual_seed(0)
    cfg = tiny_cfg(**{"loss.det_2d": 1.0})
    model = Perception(model_params(cfg)).train()
    batch = random_batch(cfg)
    out = model(batch)
    assert out["heatmap_2d"].shape[:3] == (2, 6, 10)
    losses = model.loss(out, batch)
    assert torch.isfinite(losses["det_2d"]) and losses["det_2d"] > 0
    losses["total"].backward()
    assert model.perspective.net[0].weight.grad.abs().sum() > 0
    assert "heatmap_2d" not in model.eval()(batch)
    assert Perception(model_params(tiny_cfg(**{"loss.det_2d": 0.0}))).perspective is None


def test_decoder_starts_from_the_dense_branch():
    """DetSegHead.dense_prior_*: with the residual heads silent, the first layer's class logits are the
    heatmap at the seed cells and its box codes the dense codes there (a track's own box for a track)."""
    torch.manual_seed(0)
    cfg = tiny_cfg()
    head = DetSegHead(det_params(cfg)).eval()
    with torch.no_grad():
        for lin in [*head.cls_heads, *(r[-1] for r in head.reg_heads)]:
            lin.weight.zero_()
            lin.bias.zero_()
        bev = torch.randn(1, cfg.model.embed, 16, 16)
        queries, mask, boxes = track_inputs(cfg, 1)
        out = head(bev, queries, mask, boxes)
        heat, dense = head.heatmap(bev), head.dense_reg(bev)
        _, _, idx = head.select_queries(bev, heat)
    qd = idx.shape[1]
    seeds = heat.flatten(2)[0][:, idx[0]].T                                   # (Qd, 10)
    assert torch.allclose(out["det_logits_layers"][0, 0, :qd], seeds, atol=1e-5)
    assert torch.allclose(out["det_codes_layers"][0, 0, :qd], dense.flatten(2)[0][:, idx[0]].T, atol=1e-5)
    track_code = encode_boxes(boxes[0, :2], boxes[0, :2, :2], head.cell_size)
    assert torch.allclose(out["det_codes_layers"][0, 0, qd:qd + 2], track_code, atol=1e-5)


def test_perspective_targets_use_the_feature_cell_of_the_pixel():
    """Pixel 47 (the last of stride-8 cell 5) peaks in cell 5, pixel 48 in cell 6 (cell j covers 8j..8j+7)."""
    from rctad.model.perspective_head import perspective_targets
    cfg = tiny_cfg()
    box = {"boxes": torch.tensor([[12.0, 0.0, 1.5, 2.0, 4.5, 1.6, 0.0, 0.0, 0.0]]), "labels": torch.tensor([0]),
           "num_pts": torch.tensor([5])}
    for u, cell in ((47.0, 5), (48.0, 6)):
        k, t = rig(1, HW)
        k[0, 0, 0, 2], k[0, 0, 1, 2] = u, 23.0                                  # CAM_FRONT principal point
        heat = perspective_targets([box], k, t, HW, (HW[0] // 8, HW[1] // 8), cfg.data.bev_range)
        assert (heat[0, 0, 0] == 1).nonzero().tolist() == [[2, cell]]
