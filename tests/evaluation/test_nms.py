"""Class-wise circle NMS (rctad/evaluation/nms.py): the radius boundary, classes apart, ties, the
choice of radii from per-class APs, the config key's checks, decoding with and without it, and a
shipped model card's `inference` keys reaching the evaluated config."""
import json
import shutil

import numpy as np
import pytest
import torch

from rctad import __version__
from rctad.config import DETECTION_CLASSES, ConfigError, build_config
from rctad.evaluation.nms import choose_radii, circle_nms, nms_submission
from rctad.evaluation.decode import DecodeSettings
from rctad.evaluation.outputs import decode_sample

R = [1.0] * len(DETECTION_CLASSES)


def test_a_box_exactly_at_the_radius_is_kept_and_one_just_inside_is_dropped():
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.999]])
    scores = np.array([0.9, 0.8, 0.7])
    assert circle_nms(xy, scores, np.zeros(3, int), R).tolist() == [0, 1]


def test_classes_do_not_suppress_each_other_and_radius_zero_keeps_all():
    xy = np.zeros((4, 2))
    scores = np.array([0.5, 0.9, 0.7, 0.6])
    labels = np.array([0, 0, 1, 2])
    radii = [1.0, 0.0, 1.0] + [1.0] * 7
    assert circle_nms(xy, scores, labels, radii).tolist() == [1, 2, 3]          # class 0: box 1 wins over box 0
    assert circle_nms(xy, scores, np.array([1, 1, 1, 1]), radii).tolist() == [1, 2, 3, 0]
    assert circle_nms(xy, scores, labels, [2.0]).tolist() == [1, 2, 3]          # one radius for every class


def test_suppression_is_by_kept_boxes_only_and_ties_keep_the_lower_index():
    # 1 is suppressed by 0; 2 is 1.5 m from 0 and only 0.8 m from the suppressed 1: it stays
    xy = np.array([[0.0, 0.0], [0.7, 0.0], [1.5, 0.0]])
    assert circle_nms(xy, np.array([0.9, 0.8, 0.7]), np.zeros(3, int), R).tolist() == [0, 2]
    tie = circle_nms(np.zeros((2, 2)), np.array([0.5, 0.5]), np.zeros(2, int), R)
    assert tie.tolist() == [0]
    assert circle_nms(np.zeros((0, 2)), np.zeros(0), np.zeros(0, int), R).tolist() == []


def test_submission_nms_uses_global_centres_and_keeps_empty_samples():
    entry = lambda x, s, name="car": {"translation": [x, 5.0, 0.0], "detection_score": s, "detection_name": name}
    sub = {"meta": {}, "results": {"a": [entry(0.0, 0.4), entry(0.5, 0.9), entry(0.5, 0.8, "truck")], "b": []}}
    out = nms_submission(sub, R)
    assert [e["detection_score"] for e in out["results"]["a"]] == [0.9, 0.8] and out["results"]["b"] == []
    assert out["meta"] == {} and len(sub["results"]["a"]) == 3                 # the input is left as it was


def test_choose_radii_takes_each_class_best_the_smallest_on_ties_and_zero_when_undefined():
    ap = {0.0: {"car": 0.30, "truck": 0.20, "bus": None},
          1.0: {"car": 0.35, "truck": 0.25, "bus": None},
          2.0: {"car": 0.34, "truck": 0.25, "bus": None}}
    radii = dict(zip(DETECTION_CLASSES, choose_radii(ap)))
    assert radii["car"] == 1.0 and radii["truck"] == 1.0 and radii["bus"] == 0.0
    assert radii["pedestrian"] == 0.0                                           # absent from every radius


def test_config_key_takes_none_one_or_ten_radii_at_least_zero():
    assert build_config("tiny").decode.det_nms_radii == ()
    assert build_config("tiny", overrides={"decode.det_nms_radii": "1.5"}).decode.det_nms_radii == (1.5,)
    assert len(build_config("tiny", overrides={"decode.det_nms_radii": [1.0] * 10}).decode.det_nms_radii) == 10
    for bad in ("1,2", "-1"):
        with pytest.raises(ConfigError, match="decode.det_nms_radii takes 1 or 10 radii >= 0"):
            build_config("tiny", overrides={"decode.det_nms_radii": bad})


def _out(xy, scores, label):
    q = len(scores)
    logits = torch.full((1, q, len(DETECTION_CLASSES)), -20.0)
    logits[0, torch.arange(q), label] = torch.logit(torch.tensor(scores))
    boxes = torch.zeros(1, q, 9)
    boxes[0, :, :2] = torch.tensor(xy)
    return {"det_logits": logits, "det_boxes": boxes, "track_ids": torch.arange(q)[None]}


def test_decoding_applies_the_radii_before_the_cap_and_carries_ids_along():
    out = _out([[0.0, 0.0], [0.3, 0.0], [5.0, 0.0]], [0.6, 0.9, 0.5], 0)
    batch = {"sample_token": ["s"], "scene_name": ["x"], "command": torch.tensor([2])}
    plain = decode_sample(out, batch, 0, 0)
    assert plain.track_ids.tolist() == [1, 0, 2]
    nms = decode_sample(out, batch, 0, 0, DecodeSettings(det_nms_radii=(1.0,)))
    assert nms.track_ids.tolist() == [1, 2] and np.allclose(nms.scores, [0.9, 0.5])
    assert decode_sample(out, batch, 0, 0, DecodeSettings(det_nms_radii=(1.0,)), max_boxes=1).track_ids.tolist() == [1]
    assert decode_sample(out, batch, 0, 0, DecodeSettings(det_nms_radii=(0.0,))).track_ids.tolist() == [1, 0, 2]   # =0: off


def test_a_card_inference_key_reaches_the_evaluated_config_and_a_set_wins(small_checkpoint, tmp_path, monkeypatch):
    from rctad import zoo
    from rctad.runtime.model_io import load_model_for_eval
    from rctad.zoo import card_for_weights
    folder = tmp_path / "weights"
    folder.mkdir()
    shutil.copy(small_checkpoint, folder / "nms-test.pt")
    card = {"name": "nms-test", "weights": "nms-test.pt", "sha256": zoo.sha256_file(folder / "nms-test.pt"),
            "code_version": __version__, "data": {}, "inference": {"decode.det_nms_radii": [2.0] * 10}}
    (folder / "nms-test.json").write_text(json.dumps(card))
    monkeypatch.setenv(zoo.WEIGHTS_DIR_ENV, str(folder))
    assert card_for_weights(folder / "nms-test.pt") is not None
    assert "its card sets decode.det_nms_radii=2,2,2,2,2,2,2,2,2,2 (a --set wins)" in zoo.resolve_checkpoint("nms-test").why
    _, cfg = load_model_for_eval(folder / "nms-test.pt", {}, torch.device("cpu"))
    assert cfg.decode.det_nms_radii == (2.0,) * 10
    _, cfg = load_model_for_eval(folder / "nms-test.pt", {"decode.det_nms_radii": ()}, torch.device("cpu"))
    assert cfg.decode.det_nms_radii == ()
    _, cfg = load_model_for_eval(small_checkpoint, {}, torch.device("cpu"))      # not a shipped file: none
    assert cfg.decode.det_nms_radii == ()
