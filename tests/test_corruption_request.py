"""`--severity` parsed once, against SEVERITIES."""
import pytest

from rctad.corruptions.base import SEVERITIES
from rctad.corruptions.request import parse_severities
from rctad.errors import UserError


def test_severity_forms():
    assert parse_severities("3") == (3,)
    assert parse_severities(" 1,3,5 ") == (1, 3, 5)
    assert parse_severities("ALL") == tuple(SEVERITIES)


@pytest.mark.parametrize("bad", ["0", "6", "x", "", "1,,9"])
def test_bad_severity_is_one_clear_error(bad):
    with pytest.raises(UserError, match=r"--severity must be 1\.\.5, a list like 1,3,5, or 'all'"):
        parse_severities(bad)


def test_the_parsed_level_travels_as_it_is_to_the_schedule_and_its_record():
    from rctad.evaluation.grid import GridSpec
    spec = GridSpec(corrupt="fog:2,motion_blur", severities=parse_severities("1,5"), cameras="k:3")
    assert spec.conditions() == [("fog", 2), ("motion_blur", 1), ("motion_blur", 5)]
    for name, level in spec.conditions():
        schedule = spec.schedule(name, level, seed=7)
        assert schedule.severity.at(0, 10) == level and schedule.severity.at(9, 10) == level
        assert schedule.record() == {"type": name, "severity": level, "frames": "all", "cameras": "k:3", "seed": 7}


def test_a_ramp_given_to_eval_says_where_ramps_belong():
    with pytest.raises(UserError, match="rctad corrupt export"):
        parse_severities("ramp:1:5")
