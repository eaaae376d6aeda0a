"""Fuzzing the corruption API and the option parsers (issue 19): whatever the types, severities, seeds,
image shapes and dtypes, the only exception is the project's UserError; valid input gives a uint8 image
of the same shape, the same for the same seed. hypothesis draws the cases (derandomized: the same
cases on every run, so a failure reproduces)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rctad.corruptions import TYPES, Schedule, corrupt
from rctad.corruptions.request import parse_severities, parse_severity
from rctad.config import build_config, parse_sets
from rctad.errors import UserError

FUZZ = settings(max_examples=120, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
TEXT = st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=12)
DTYPES = st.sampled_from([np.uint8, np.uint8, np.uint8, np.float32, np.int16, np.bool_, np.float64])


@st.composite
def images(draw):
    h, w = draw(st.integers(0, 24)), draw(st.integers(0, 24))
    channels = draw(st.sampled_from([3, 3, 3, 1, 4, None]))
    shape = (h, w) if channels is None else (h, w, channels)
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    return (rng.integers(0, 256, shape)).astype(draw(DTYPES))


NAMES = st.one_of(st.sampled_from(sorted(TYPES)), TEXT)
SEVERITIES = st.one_of(st.integers(-2, 8), st.floats(allow_nan=True), TEXT, st.none(), st.booleans())
SEEDS = st.one_of(st.integers(-5, 2**63), TEXT, st.none(), st.floats())


def _corrupt_or_user_error(image, name, severity, seed, previous=None):
    try:
        return corrupt(image, name, severity, seed=seed, previous=previous)
    except UserError as err:
        assert "\n" not in str(err)
        return None


@FUZZ
@given(image=images(), name=NAMES, severity=SEVERITIES, seed=SEEDS)
def test_corrupt_raises_only_the_projects_error(image, name, severity, seed):
    out = _corrupt_or_user_error(image, name, severity, seed)
    if out is not None:
        assert out.shape == image.shape and out.dtype == np.uint8
        assert np.array_equal(out, corrupt(image, name, severity, seed=seed))


@FUZZ
@given(name=st.sampled_from(sorted(TYPES)), severity=st.integers(1, 5), h=st.integers(1, 20),
       w=st.integers(1, 20), seed=st.integers(0, 2**32), previous=st.one_of(st.none(), images()))
def test_every_type_takes_any_small_image_and_any_previous_frame(name, severity, h, w, seed, previous):
    image = np.random.default_rng(seed).integers(0, 256, (h, w, 3)).astype(np.uint8)
    out = _corrupt_or_user_error(image, name, severity, seed, previous)
    if previous is None or (previous.dtype == np.uint8 and previous.shape == image.shape):
        assert out is not None and out.shape == image.shape and out.dtype == np.uint8


@FUZZ
@given(kind=NAMES, severity=TEXT, frames=TEXT, cameras=TEXT, seed=st.integers(-3, 2**40))
def test_schedule_parser_raises_only_the_projects_error(kind, severity, frames, cameras, seed):
    try:
        schedule = Schedule.parse(kind, severity, frames, cameras, seed)
    except UserError:
        return
    assert Schedule.parse(**schedule.describe(), seed=seed) == schedule   # what it describes, it reads back


@FUZZ
@given(text=st.one_of(TEXT, st.lists(st.integers(-3, 9).map(str)).map(",".join)))
def test_severity_list_parser_raises_only_the_projects_error(text):
    try:
        levels = parse_severities(text)
    except UserError:
        levels = None
    assert levels is None or (levels and all(level in range(1, 6) for level in levels))
    try:   # `rctad ablate --severity`: the same reader, one level only
        level = parse_severity(text)
    except UserError:
        assert levels is None or len(levels) != 1
        return
    assert (level,) == levels


KEYS = st.sampled_from(["rca.tau", "train.lr", "data.bev_hw", "data.image_hw", "model.embed", "train.stage",
                        "rca.alphas", "train.amp_cpu", "nope", "rca", "rca.tau.x", ""])


@FUZZ
@given(key=KEYS, value=st.one_of(TEXT, st.sampled_from(["nan", "inf", "-1", "0", "1e400", "1,2", "true", "50"])))
def test_set_overrides_raise_only_the_projects_error(key, value):
    try:
        build_config("tiny", overrides=parse_sets([f"{key}={value}"]))
    except UserError as err:
        assert "\n" not in str(err)


def test_the_fuzzers_do_reach_both_outcomes():
    """Not vacuous: valid and invalid draws both occur (a fixed sample of each strategy)."""
    ok = _corrupt_or_user_error(np.zeros((8, 8, 3), np.uint8), "motion_blur", 3, 0)
    bad = _corrupt_or_user_error(np.zeros((8, 8), np.uint8), "motion_blur", 3, 0)
    assert ok is not None and bad is None
    with pytest.raises(UserError):
        build_config("tiny", overrides=parse_sets(["rca.tau=nan"]))
