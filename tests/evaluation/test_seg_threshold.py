"""Per-class segmentation thresholds (rctad/evaluation/seg_threshold.py): the default is the 0.5 cut,
the sweep accumulates over the split as Table IV does, the choice is per class, and `decode.seg_thresholds`
is checked and reaches the decoded masks."""
import numpy as np
import pytest
import torch

from rctad.config import SEG_CLASSES, ConfigError, build_config, parse_sets
from rctad.evaluation.segmentation import evaluate_segmentation
from rctad.evaluation.seg_threshold import (ThresholdSweep, choose_thresholds, class_thresholds,
                                            threshold_masks)


def test_empty_means_one_half_and_the_cut_is_strict():
    assert class_thresholds(()).tolist() == [0.5] * len(SEG_CLASSES)
    assert class_thresholds((0.3,), 2).tolist() == [0.3, 0.3]
    prob = np.array([[[0.5, 0.5000001]], [[0.3, 0.31]]], dtype=np.float32)        # (2, 1, 2); float32(0.3) > 0.3
    assert threshold_masks(prob).tolist() == [[[0, 1]], [[0, 0]]]                  # > 0.5, not >=
    assert threshold_masks(prob, (0.5, 0.3)).tolist() == [[[0, 1]], [[0, 1]]]      # per class, in float32
    with pytest.raises(ValueError):
        class_thresholds((0.1, 0.2, 0.3), 2)


def test_sweep_accumulates_over_the_split_like_table_iv():
    rng = np.random.default_rng(0)
    probs = rng.random((3, 2, 4, 5))                                               # 3 samples, 2 classes
    gt = rng.random((3, 2, 4, 5)) > 0.6
    sweep = ThresholdSweep((0.3, 0.5, 0.7), classes=("a", "b"))
    for p, g in zip(probs, gt):
        sweep.add(p, g)
    for i, t in enumerate((0.3, 0.5, 0.7)):
        ref = evaluate_segmentation((probs > t).astype(np.uint8), gt, classes=("a", "b"))
        assert sweep.iou()[i].tolist() == pytest.approx([ref.iou["a"], ref.iou["b"]])
    # total intersection / total union, not a mean of per-sample IoUs
    one = ThresholdSweep((0.5,), classes=("a",))
    one.add(np.array([[[0.9, 0.9]]]), np.array([[[True, True]]]))                 # IoU 1 on 2 cells
    one.add(np.array([[[0.9, 0.1, 0.1, 0.1]]]), np.array([[[True, True, True, True]]]))   # 1 / 4
    assert one.iou()[0, 0] == pytest.approx(3 / 6)                                 # mean of samples: 0.625


def test_each_class_takes_its_best_candidate_ties_nearest_one_half():
    sweep = ThresholdSweep((0.3, 0.5, 0.7), classes=("low", "high", "flat", "empty"))
    sweep.intersection[:] = [[8, 1, 5, 0], [6, 4, 5, 0], [2, 6, 5, 0]]
    sweep.union[:] = [[10, 10, 10, 0], [10, 10, 10, 0], [10, 10, 10, 0]]
    assert choose_thresholds(sweep) == (0.3, 0.7, 0.5, 0.5)


def test_config_refuses_bad_thresholds_and_decoding_uses_them():
    with pytest.raises(ConfigError, match="decode.seg_thresholds"):
        build_config("tiny", overrides=parse_sets(["decode.seg_thresholds=0.5,0.5"]))
    with pytest.raises(ConfigError, match="decode.seg_thresholds"):
        build_config("tiny", overrides=parse_sets(["decode.seg_thresholds=1.0"]))
    cfg = build_config("tiny", overrides=parse_sets(["decode.seg_thresholds=0.2,0.3,0.4,0.5,0.6,0.7"]))
    assert cfg.decode.seg_thresholds == (0.2, 0.3, 0.4, 0.5, 0.6, 0.7)
    with pytest.raises(ConfigError, match="'model.seg_thresholds' is now 'decode.seg_thresholds'"):
        build_config("tiny", overrides=parse_sets(["model.seg_thresholds=0.5"]))

    from rctad.evaluation.outputs import decode_sample
    logits = torch.logit(torch.full((1, len(SEG_CLASSES), 2, 2), 0.45))           # every cell at p = 0.45
    out = {"seg_logits": logits, "det_logits": None}
    batch = {"sample_token": ["t"], "scene_name": ["s"], "command": torch.tensor([0])}
    default = decode_sample(out, batch, 0, 0).seg
    from rctad.evaluation.decode import DecodeSettings
    cut = decode_sample(out, batch, 0, 0, DecodeSettings.from_config(cfg)).seg
    assert default.sum() == 0
    assert [int(m.all()) for m in cut] == [1, 1, 1, 0, 0, 0]
