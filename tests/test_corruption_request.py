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
