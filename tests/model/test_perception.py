"""Perception half: backbone keys, encoder geometry, heads' shapes and gradients, losses."""
from __future__ import annotations

import json
import math

import pytest
import torch
import torch.nn.functional as F

from rctad.config import build_config
from rctad.errors import UserError
from rctad.geometry import BevGrid
from rctad.model.backbone import ResNet, load_torchvision_weights
from rctad.model.bev_encoder import SpatialCrossAttention, reference_points_to_pixels
from rctad.model.det_head import INVALID_LOGIT, DetSegHead, decode_boxes, encode_boxes
from rctad.model.matcher import match_detections, polyline_orders
from rctad.model.perception import Perception
from rctad.model.perception_loss import perception_loss, segmentation_loss
from rctad.model.params import det_params, loss_params, model_params

HW = (64, 176)
CAM_YAWS = (0.0, -0.96, -1.92, math.pi, 1.92, 0.96)  # CAMERAS order, radians about ego +z


def tiny_cfg(**extra):
    sets = {"data.image_hw": HW, "data.bev_hw": (16, 16), "model.num_queries": 24, "model.max_instances": 5,
            "model.num_map_queries": 6}
    sets.update(extra)
    return build_config("tiny", overrides=sets)


def cam_to_ego(yaw: float, pos=(1.0, 0.0, 1.5)) -> torch.Tensor:
    """Camera (x right, y down, z forward) looking along ego yaw, at ego position pos."""
    base = torch.tensor([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    c, s = math.cos(yaw), math.sin(yaw)
    rz = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    t = torch.eye(4)
    t[:3, :3], t[:3, 3] = rz @ base, torch.tensor(pos)
    return t


def rig(b: int, hw=HW, f: float = 60.0):
    h, w = hw
    k = torch.tensor([[f, 0.0, w / 2], [0.0, f, h / 2], [0.0, 0.0, 1.0]])
    return k.expand(b, 6, 3, 3).clone(), torch.stack([cam_to_ego(y) for y in CAM_YAWS]).expand(b, 6, 4, 4).clone()


def random_batch(cfg, b: int = 2, seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    k, t = rig(b, tuple(cfg.data.image_hw))
    line = torch.stack([torch.linspace(-20, 20, 20), torch.full((20,), 3.0)], -1)
    ring = torch.tensor([[5.0, 5.0], [5.0, 8.0], [8.0, 8.0], [8.0, 5.0]]).repeat_interleave(5, 0)
    ring[-1] = ring[0]
    targets = [{
        "boxes": torch.tensor([[10.0, 2.0, 0.5, 2.0, 4.5, 1.6, 0.3, 1.0, 0.0],
                               [-5.0, -8.0, 0.5, 0.6, 0.6, 1.7, 0.0, 0.0, 0.0]]),
        "labels": torch.tensor([0, 8]), "vel_valid": torch.tensor([True, False]),
        "map_labels": torch.tensor([1, 0]), "map_points": torch.stack([line, ring]),
    } for _ in range(b)]
    hb, wb = cfg.data.bev_hw
    return {"images": torch.randn(b, 6, 3, *cfg.data.image_hw, generator=g), "intrinsics": k, "cam_to_ego": t,
            "seg": (torch.rand(b, 6, hb, wb, generator=g) > 0.8).float(), "targets": targets,
            "valid": torch.ones(b, dtype=torch.bool)}


def track_inputs(cfg, b: int):
    k = cfg.model.max_instances
    queries = torch.randn(b, k, cfg.model.embed)
    mask = torch.zeros(b, k, dtype=torch.bool)
    mask[:, :2] = True
    boxes = torch.zeros(b, k, 9)
    boxes[:, 0, :2] = torch.tensor([10.0, 2.0])
    boxes[:, 1, :2] = torch.tensor([-5.0, -7.0])
    return queries, mask, boxes


# ---------------------------------------------------------------- model: shapes, gradients, losses

@pytest.fixture(scope="module")
def model_and_out():
    torch.manual_seed(0)
    cfg = tiny_cfg()
    model = Perception(model_params(cfg)).train()
    batch = random_batch(cfg)
    out = model(batch, *track_inputs(cfg, 2))
    losses = model.loss(out, batch)
    losses["total"].backward()
    return cfg, model, batch, out, losses


def test_output_shapes(model_and_out):
    cfg, _, _, out, _ = model_and_out
    q = cfg.model.num_queries + cfg.model.max_instances
    c, (hb, wb), m = cfg.model.embed, cfg.data.bev_hw, cfg.model.num_map_queries
    expect = {"bev": (2, c, hb, wb), "det_logits": (2, q, 10), "det_boxes": (2, q, 9), "query_feats": (2, q, c),
              "query_valid": (2, q), "track_slot": (2, q), "heatmap": (2, 10, hb, wb),
              "dense_boxes": (2, 10, hb, wb), "seg_logits": (2, 6, hb, wb), "map_logits": (2, m, 3),
              "map_points": (2, m, 20, 2), "map_feats": (2, m, c),
              "det_logits_layers": (cfg.model.decoder_layers, 2, q, 10)}
    assert {k: tuple(out[k].shape) for k in expect} == expect
    rx, ry = cfg.data.map_range_xy
    assert out["map_points"][..., 0].abs().max() <= rx and out["map_points"][..., 1].abs().max() <= ry


def test_track_slots_and_empty_slots(model_and_out):
    cfg, _, _, out, _ = model_and_out
    qd, k = cfg.model.num_queries, cfg.model.max_instances
    assert (out["track_slot"][:, :qd] == -1).all()
    assert out["track_slot"][0, qd:].tolist() == list(range(k))
    assert out["query_valid"][:, :qd + 2].all() and not out["query_valid"][:, qd + 2:].any()
    assert (out["det_logits"][:, qd + 2:] == INVALID_LOGIT).all()


def test_losses_finite_and_every_parameter_gets_a_gradient(model_and_out):
    _, model, _, _, losses = model_and_out
    for name in ("det", "det_heatmap", "seg", "map", "total"):
        assert torch.isfinite(losses[name]) and losses[name] > 0, name
    missing = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert not missing, missing
    assert all(torch.isfinite(p.grad).all() for p in model.parameters())


def test_padded_slot_adds_no_loss():
    torch.manual_seed(0)
    cfg = tiny_cfg()
    model = Perception(model_params(cfg)).eval()
    batch = random_batch(cfg)
    batch["valid"] = torch.tensor([True, False])
    with torch.no_grad():
        out = model(batch)
        a = model.loss(out, batch)
        batch["targets"][1] = {**batch["targets"][1], "boxes": batch["targets"][1]["boxes"] + 7.0}
        batch["seg"][1] = 1 - batch["seg"][1]
        b = model.loss(out, batch)
    assert all(torch.allclose(a[k], b[k]) for k in a)


def test_seg_pos_weight_scales_the_bce_of_positive_cells_of_its_class_only():
    torch.manual_seed(0)
    logits = torch.randn(2, 6, 4, 4)
    gt = torch.rand(2, 6, 4, 4) > 0.7
    valid = torch.tensor([True, True])
    base = segmentation_loss(logits, gt, valid)
    assert torch.allclose(segmentation_loss(logits, gt, valid, (1.0,) * 6), base)
    heavier = segmentation_loss(logits, gt, valid, (1.0,) * 5 + (3.0,))
    pos_bce = F.binary_cross_entropy_with_logits(logits[:, 5], gt[:, 5].float(), reduction="none")[gt[:, 5]]
    expected = base + 2.0 * pos_bce.sum() / logits.numel()   # BCE mean over the 2 x 6 x 4 x 4 elements
    assert torch.allclose(heavier, expected, atol=1e-6)


def test_box_code_round_trip():
    cell = torch.tensor([2.0, 2.0])
    boxes = torch.tensor([[10.0, -3.0, 0.4, 1.9, 4.4, 1.5, 2.5, 3.0, -1.0]])
    ref = torch.tensor([[9.0, -2.0]])
    back = decode_boxes(encode_boxes(boxes, ref, cell), ref, cell)
    assert torch.allclose(back, boxes, atol=1e-5)


def test_hungarian_pairs_each_gt_with_its_nearest_query():
    cell = torch.tensor([2.0, 2.0])
    gt = torch.tensor([[10.0, 0, 0, 2, 4, 1.5, 0, 0, 0], [-10.0, 5, 0, 2, 4, 1.5, 0, 0, 0]])
    preds = torch.stack([gt[1] + 0.1, torch.tensor([40.0, 40, 0, 2, 4, 1.5, 0, 0, 0]), gt[0] - 0.1])
    logits = torch.zeros(3, 10)
    q, t = match_detections(logits, preds, torch.ones(3, dtype=torch.bool), gt, torch.tensor([0, 0]), cell)
    assert dict(zip(t.tolist(), q.tolist())) == {0: 2, 1: 0}
    q, _ = match_detections(logits, preds, torch.tensor([True, True, False]), gt, torch.tensor([0, 0]), cell)
    assert 2 not in q.tolist()


def test_polyline_orders_open_and_closed():
    line = torch.stack([torch.arange(20.0), torch.zeros(20)], -1)
    ring = torch.tensor([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]).repeat_interleave(5, 0)
    ring[-1] = ring[0]
    orders = polyline_orders(torch.stack([line, ring]))
    assert orders.shape == (2, 38, 20, 2)
    assert {tuple(o[0].tolist()) for o in orders[0]} == {(0.0, 0.0), (19.0, 0.0)}
    starts = {tuple(o[0].tolist()) for o in orders[1]}
    assert len(starts) == 4 and all(torch.equal(o[0], o[-1]) for o in orders[1])


def test_map_loss_ignores_point_order():
    cfg = tiny_cfg()
    line = torch.stack([torch.linspace(-20, 20, 20), torch.full((20,), 3.0)], -1)
    rx, ry = cfg.data.map_range_xy
    extent = torch.tensor([rx, ry])

    def loss_for(pred_metres):
        norm = ((pred_metres / extent + 1) / 2)[None, None]
        out = {"det_logits": torch.zeros(1, 1, 10), "det_logits_layers": torch.zeros(1, 1, 1, 10),
               "det_boxes_layers": torch.zeros(1, 1, 1, 9), "det_codes_layers": torch.zeros(1, 1, 1, 10),
               "det_refs_layers": torch.zeros(1, 1, 1, 2), "query_valid": torch.ones(1, 1, dtype=torch.bool),
               "heatmap": torch.zeros(1, 10, 16, 16), "dense_boxes": torch.zeros(1, 10, 16, 16),
               "seg_logits": torch.zeros(1, 6, 16, 16), "map_logits": torch.zeros(1, 1, 3), "map_points_norm": norm}
        tg = [{"boxes": torch.zeros(0, 9), "labels": torch.zeros(0, dtype=torch.long),
               "map_labels": torch.tensor([1]), "map_points": line[None]}]
        return perception_loss(out, tg, torch.zeros(1, 6, 16, 16), loss_params(cfg))["map_pts"]
    assert loss_for(line) < 1e-6 and loss_for(line.flip(0)) < 1e-6
    assert loss_for(line + torch.tensor([0.0, 3.0])) > 0.1


# ---------------------------------------------------------------- encoder geometry

def test_reference_point_projects_to_the_hand_computed_pixel():
    k, t = rig(1)
    # front camera at (1, 0, 1.5): ego (11, 2, 1.5) is 10 m ahead, 2 m left -> x_cam = -2, y_cam = 0, z_cam = 10
    # u = 60 * -2 / 10 + 88 = 76, v = 32; the left-front camera (yaw 0.96) sees the point too
    pts = torch.tensor([[11.0, 2.0, 1.5], [-20.0, 0.0, 1.5], [1.0, 0.0, 30.0]])
    uv, valid = reference_points_to_pixels(pts, k, t, HW)
    h, w = HW
    assert torch.allclose(uv[0, 0, 0], torch.tensor([(2 * 76 + 1) / w - 1, (2 * 32 + 1) / h - 1]), atol=1e-5)
    assert valid[0, 0].tolist() == [True, False, False]                   # behind; straight above the camera
    assert valid[0, 3, 1]                                                 # the back camera sees (-20, 0)
    # the left camera (yaw +1.92 rad): a point along its optical axis lands on the principal point
    d = torch.tensor([math.cos(1.92), math.sin(1.92), 0.0])
    uv, valid = reference_points_to_pixels((torch.tensor([1.0, 0.0, 1.5]) + 8 * d)[None], k, t, HW)
    assert valid[0, 4, 0] and torch.allclose(uv[0, 4, 0], torch.tensor([1 / w, 1 / h]), atol=1e-5)


def identity_sca(heights: int) -> SpatialCrossAttention:
    """One-channel cross-attention that samples exactly at the reference points, averaging them."""
    sca = SpatialCrossAttention(1, 1, 1, heights, 1)
    with torch.no_grad():
        for lin in (sca.value_proj, sca.out_proj):
            lin.weight.fill_(1.0)
            lin.bias.zero_()
        sca.offsets.bias.zero_()
    return sca


def sample_bev(image, k, t, grid: BevGrid, height: float) -> torch.Tensor:
    """image (6, H, W) one channel per camera -> (Hb, Wb) BEV map sampled at one reference height."""
    centres = torch.as_tensor(grid.cell_centers(), dtype=torch.float32).view(-1, 2)
    pts = torch.cat([centres, torch.full((len(centres), 1), height)], -1)
    uv, valid = reference_points_to_pixels(pts, k, t, tuple(image.shape[-2:]))
    feats = [image[None, :, None]]                                         # (1, 6, 1, H, W)
    q = torch.zeros(1, len(centres), 1)
    with torch.no_grad():
        out = identity_sca(1)(q, feats, uv.unsqueeze(-2), valid.unsqueeze(-1))
    return out.view(*grid.hw)


def bright_patch(hw, uv_pixel, half: int = 2) -> torch.Tensor:
    img = torch.zeros(hw)
    u, v = round(float(uv_pixel[0])), round(float(uv_pixel[1]))
    img[max(0, v - half):v + half + 1, max(0, u - half):u + half + 1] = 1.0
    return img


@pytest.mark.parametrize("transform", ["none", "resize_crop"])
def test_bev_cell_samples_the_patch_its_point_projects_to(transform):
    grid = BevGrid(51.2, (16, 16))
    cell = (11, 8)                                     # x = 22.4 m, y = 3.2 m: only the front camera sees it
    full_hw = (128, 352)
    k, t = rig(1, full_hw, f=200.0)
    centres = torch.as_tensor(grid.cell_centers(), dtype=torch.float32).view(-1, 2)
    uv, valid = reference_points_to_pixels(torch.cat([centres, torch.full((256, 1), 0.5)], -1), k, t, full_hw)
    pix = ((uv[0, 0] + 1) * torch.tensor([full_hw[1], full_hw[0]]) - 1) / 2   # (256, 2) front-camera pixels
    target = cell[0] * 16 + cell[1]
    assert valid[0, 0, target] and not valid[0, 1:, target].any()
    images = torch.zeros(6, *full_hw)
    images[0] = bright_patch(full_hw, pix[target], half=3)
    if transform == "resize_crop":   # resize by 1/2 (128x352 -> 64x176), then keep the bottom 48 rows
        images = F.interpolate(images[None], scale_factor=0.5, mode="area")[0][:, 16:, :]
        k = k.clone()
        k[..., :2, :] *= 0.5
        k[..., 1, 2] -= 16
        wrong = k.clone()
        wrong[..., 1, 2] += 16                         # intrinsics not adjusted for the crop
        assert sample_bev(images, wrong, t, grid, 0.5)[cell] < 0.5
    bev = sample_bev(images, k, t, grid, 0.5).flatten()
    assert bev[target] > 0.8
    elsewhere = ~valid[0, 0] | ((pix - pix[target]).norm(dim=-1) > 10)   # projects > 10 px from the patch
    assert elsewhere.sum() > 200 and bev[elsewhere].max() < 0.2


def test_point_seen_by_two_cameras_is_averaged():
    grid = BevGrid(51.2, (16, 16))
    k, t = rig(1, (128, 352), f=200.0)
    images = torch.zeros(6, 128, 352)
    images[0], images[5] = 1.0, 0.5                     # front all 1, front-left all 0.5
    bev = sample_bev(images, k, t, grid, 0.5)
    centres = torch.as_tensor(grid.cell_centers(), dtype=torch.float32).view(-1, 2)
    pts = torch.cat([centres, torch.full((len(centres), 1), 0.5)], -1)
    _, valid = reference_points_to_pixels(pts, k, t, (128, 352))
    both = (valid[0, 0] & valid[0, 5] & ~valid[0, 1:5].any(0)).view(16, 16)
    only_front = (valid[0, 0] & ~valid[0, 1:].any(0)).view(16, 16)
    assert both.any() and only_front.any()
    assert torch.allclose(bev[both], torch.tensor(0.75), atol=1e-4)
    assert torch.allclose(bev[only_front], torch.tensor(1.0), atol=1e-4)


# ---------------------------------------------------------------- backbone

def torchvision_resnet_keys(depth: int) -> set[str]:
    """Key set of torchvision's resnet{depth}().state_dict(), from its architecture: a stem, four stages
    of blocks (BasicBlock: 2 conv/bn pairs, Bottleneck: 3), a downsample (conv, bn) on each stage's
    first block when stride or width changes, and fc."""
    blocks = {18: (2, 2, 2, 2), 34: (3, 4, 6, 3), 50: (3, 4, 6, 3), 101: (3, 4, 23, 3)}[depth]
    convs = 2 if depth < 50 else 3
    bn = ("weight", "bias", "running_mean", "running_var", "num_batches_tracked")
    keys = {"conv1.weight", "fc.weight", "fc.bias"} | {f"bn1.{s}" for s in bn}
    for stage, n in enumerate(blocks, start=1):
        for i in range(n):
            p = f"layer{stage}.{i}"
            for c in range(1, convs + 1):
                keys |= {f"{p}.conv{c}.weight"} | {f"{p}.bn{c}.{s}" for s in bn}
            if i == 0 and (stage > 1 or depth >= 50):
                keys |= {f"{p}.downsample.0.weight"} | {f"{p}.downsample.1.{s}" for s in bn}
    return keys


@pytest.mark.parametrize("depth,params", [(18, 11_689_512), (50, 25_557_032)])
def test_resnet_state_dict_matches_torchvision(depth, params):
    model = ResNet(depth, with_fc=True)
    sd = model.state_dict()
    assert set(sd) == torchvision_resnet_keys(depth)
    assert sum(p.numel() for p in model.parameters()) == params       # torchvision's published counts
    if depth == 50:
        assert len(sd) == 320 and tuple(sd["layer4.2.conv3.weight"].shape) == (2048, 512, 1, 1)
        assert tuple(sd["layer1.0.downsample.0.weight"].shape) == (256, 64, 1, 1)


def test_resnet_feature_strides():
    feats = ResNet(18).eval()(torch.zeros(1, 3, 64, 96))
    assert [tuple(f.shape) for f in feats] == [(1, 128, 8, 12), (1, 256, 4, 6), (1, 512, 2, 3)]


def test_load_torchvision_weights(tmp_path):
    src = ResNet(18, with_fc=True)
    path = tmp_path / "resnet18.pth"
    torch.save({k: v for k, v in src.state_dict().items() if "num_batches_tracked" not in k}, path)
    dst = ResNet(18)
    load_torchvision_weights(dst, path)
    x = torch.randn(1, 3, 64, 64)
    assert all(torch.equal(a, b) for a, b in zip(src.eval()(x), dst.eval()(x)))
    broken = dict(src.state_dict())
    del broken["layer2.0.conv1.weight"]
    broken["head.weight"] = torch.zeros(1)
    torch.save(broken, path)
    with pytest.raises(UserError, match=r"layer2\.0\.conv1\.weight.*head\.weight"):
        load_torchvision_weights(ResNet(18), path)
    with pytest.raises(UserError, match="does not exist"):
        load_torchvision_weights(ResNet(18), tmp_path / "none.pth")


def test_frozen_bn_keeps_statistics():
    model = ResNet(18, frozen_bn=True).train()
    before = model.bn1.running_mean.clone()
    model(torch.randn(2, 3, 64, 64))
    assert torch.equal(before, model.bn1.running_mean) and not model.bn1.weight.requires_grad


# ---------------------------------------------------------------- a batch from the synthetic data

def test_forward_backward_on_synthetic_batch(small_dataroot):
    from rctad.data.build import load_records
    from rctad.data.frames import FrameDataset, collate
    cfg = tiny_cfg()
    version = "v1.0-mini"
    splits = small_dataroot / version / "splits.json"
    split = next(iter(json.loads(splits.read_text()))) if splits.is_file() else cfg.data.train_split
    records = load_records(small_dataroot, version, split, cfg.data, use_cache=False)
    ds = FrameDataset(records, small_dataroot, cfg.data.image_hw, decode_threads=1)
    batch = collate([ds[0], ds[1]])
    torch.manual_seed(0)
    model = Perception(model_params(cfg)).train()
    out = model(batch)
    losses = model.loss(out, batch)
    losses["total"].backward()
    assert torch.isfinite(losses["total"])
    assert out["seg_logits"].shape == batch["seg"].shape
    assert model.encoder.bev_queries.grad.abs().sum() > 0


def test_det_head_without_tracks():
    cfg = tiny_cfg()
    head = DetSegHead(det_params(cfg))
    out = head(torch.randn(1, cfg.model.embed, 16, 16))
    assert out["det_logits"].shape == (1, cfg.model.num_queries, 10)
    assert (out["track_slot"] == -1).all()
