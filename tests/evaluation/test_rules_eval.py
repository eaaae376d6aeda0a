"""The BEV segmentation rules pinned by hand-computed cases (issue 21): IoU accumulated over the split
(total intersection / total union, not a mean of per-sample IoUs), classes without a union left out of
the mIoU, the range bands half-open at their edges with the empty ones dropped, and invariance to
sample order (hypothesis). Needs no conftest (benchmarks/mutation.py runs it with --noconftest)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rctad.config import SEG_CLASSES
from rctad.evaluation import segmentation as S
from rctad.geometry import BevGrid

TWO = ("a", "b")
HW = (4, 4)


def masks(*cells_per_class, hw=(2, 2)):
    """One sample: per class, the flat indices of the cells set -> (C, H, W) bool."""
    out = np.zeros((len(cells_per_class), *hw), bool)
    for c, cells in enumerate(cells_per_class):
        out[c].flat[list(cells)] = True
    return out


def test_iou_is_accumulated_over_the_split_not_averaged():
    acc = S.SegmentationAccumulator(TWO)
    acc.add(masks([0], []), masks([0], []))  # class a: 1 / 1
    acc.add(masks([0, 1, 2], []), masks([3], []))  # class a: 0 / 4
    res = acc.result()
    assert res.iou == {"a": pytest.approx(0.2), "b": None}  # (1 + 0) / (1 + 4), per-sample mean would be .5
    assert res.miou == pytest.approx(0.2) and res.num_samples == 2
    assert res.to_dict() == {"protocol": S.PROTOCOL, "grid": {}, "IoU": res.iou, "mIoU": res.miou, "num_samples": 2}


def test_miou_over_the_classes_that_have_a_union():
    res = S.evaluate_segmentation(np.stack([masks([0, 1], [2]), masks([], [])]),
                                  np.stack([masks([1], [2, 3]), masks([], [])]), classes=TWO)
    assert res.iou == {"a": 0.5, "b": 0.5} and res.miou == 0.5
    res = S.evaluate_segmentation(masks([0], [1])[None], masks([0], [0])[None], classes=TWO)
    assert res.iou == {"a": 1.0, "b": 0.0} and res.miou == 0.5
    empty = S.SegmentationAccumulator(TWO).result()
    assert empty.iou == {"a": None, "b": None} and empty.miou is None and empty.num_samples == 0


def test_shape_checks():
    acc = S.SegmentationAccumulator(TWO)
    with pytest.raises(ValueError, match="differ in shape"):
        acc.add(masks([0], []), masks([0], [], hw=(2, 3)))
    with pytest.raises(ValueError, match="3 classes, expected 2"):
        acc.add(masks([0], [], []), masks([0], [], []))
    assert S.SegmentationAccumulator().classes == SEG_CLASSES
    grid_acc = S.SegmentationAccumulator(TWO, BevGrid(40.0, (8, 8)))
    with pytest.raises(ValueError, match="the grid is"):
        grid_acc.add(masks([0], []), masks([0], []))


def test_range_bands_half_open_with_cell_counts():
    grid = BevGrid(40.0, (8, 8))  # 10 m cells, centres +-5, 15, 25, 35: Chebyshev 5 / 15 / 25 / 35
    names, band = S.range_bands(grid)
    assert names == ["0-15 m", "15-30 m", "30-40 m"]
    assert [int((band == k).sum()) for k in range(3)] == [4, 32, 28]  # 15 m exactly lies in the 2nd band
    dist = np.abs(grid.cell_centers()).max(axis=-1)
    assert set(dist[band == 1].tolist()) == {15.0, 25.0}


def test_range_bands_drop_edges_without_cells():
    names, band = S.range_bands(BevGrid(10.0, (2, 2)))  # every centre at 5 m: no cell beyond 15 m
    assert names == ["0-10 m"] and band.tolist() == [[0, 0], [0, 0]]
    names, band = S.range_bands(BevGrid(40.0, (4, 4)))  # centres at 10 and 30 m: [15, 30) is empty
    assert names == ["0-15 m", "15-40 m"] and int((band == 1).sum()) == 12
    names, _ = S.range_bands(BevGrid(40.0, (8, 8)), edges=(5.0, 30.0))  # [0, 5) empty: 5 is dropped
    assert names == ["0-30 m", "30-40 m"]


def test_range_band_checks_start_at_zero_and_at_the_last_kept_edge():
    names, _ = S.range_bands(BevGrid(2.0, (4, 4)), edges=(1.0,))  # centres at 0.5 and 1.5 m
    assert names == ["0-1 m", "1-2 m"]                             # the first band starts at 0, not 1
    # centres at 5 / 15 / 25 / 35 m: after 10 and 20, the edge 22 leaves [20, 22) empty and is dropped
    names, _ = S.range_bands(BevGrid(40.0, (8, 8)), edges=(10.0, 20.0, 22.0))
    assert names == ["0-10 m", "10-20 m", "20-40 m"]


def test_grid_dict_of_a_grid_that_is_not_square():
    assert S.grid_dict(BevGrid(40.0, (4, 8))) == {"range_m": 40.0, "hw": [4, 8], "resolution_m": [20.0, 10.0],
                                                  "frame": "ego, row +x forward, column +y left"}


def test_bands_accumulate_per_band_and_grid_dict():
    grid = BevGrid(40.0, HW)
    acc = S.SegmentationAccumulator(TWO, grid)
    centre, outer = 5, 0  # flat cells: (1, 1) at 10 m, (0, 0) at 30 m
    acc.add(masks([centre, outer], [], hw=HW), masks([centre], [outer], hw=HW))
    res = acc.result()
    assert res.by_range == {"0-15 m": {"IoU": {"a": 1.0, "b": None}, "mIoU": 1.0},
                            "15-40 m": {"IoU": {"a": 0.0, "b": 0.0}, "mIoU": 0.0}}
    assert res.iou == {"a": 0.5, "b": 0.0}
    assert res.grid == {"range_m": 40.0, "hw": [4, 4], "resolution_m": [20.0, 20.0],
                        "frame": "ego, row +x forward, column +y left"}
    d = res.to_dict()
    assert d["by_range"]["bands"] == res.by_range and "max(|x|, |y|)" in d["by_range"]["distance"]
    assert S.evaluate_segmentation(masks([0], [])[None], masks([0], [])[None], grid={"x": 1}, classes=TWO).grid == {"x": 1}
    assert "by_range" not in S.evaluate_segmentation(masks([0], [])[None], masks([0], [])[None], classes=TWO).to_dict()
    via = S.evaluate_segmentation(masks([centre], [], hw=HW)[None], masks([centre], [], hw=HW)[None], grid=grid, classes=TWO)
    assert via.by_range["0-15 m"]["mIoU"] == 1.0 and via.grid["hw"] == [4, 4]


@settings(max_examples=25, deadline=None, derandomize=True)
@given(st.integers(0, 2**16), st.permutations(range(5)))
def test_iou_invariant_to_sample_order_and_batching(seed, order):
    rng = np.random.default_rng(seed)
    pred, gt = rng.random((5, 2, 4, 4)) < 0.5, rng.random((5, 2, 4, 4)) < 0.4
    whole = S.evaluate_segmentation(pred, gt, classes=TWO)
    acc = S.SegmentationAccumulator(TWO)
    for k in order:
        acc.add(pred[k], gt[k].astype(np.uint8))
    one_by_one = acc.result()
    assert one_by_one.iou == pytest.approx(whole.iou) and one_by_one.num_samples == 5
