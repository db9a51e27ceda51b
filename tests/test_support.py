"""The test helpers that decide what "the same" means: a golden file is matched within a tolerance, not to the bit."""

from __future__ import annotations

import pytest
from support import assert_json_close


def test_last_bit_differences_pass():
    assert_json_close({"a": [9.64266262690015, -8.42e-17], "n": 3}, {"a": [9.642662626900147, -3.13e-17], "n": 3})


@pytest.mark.parametrize(
    ("actual", "expected", "where"),
    [
        ({"a": 1.0 + 1e-6}, {"a": 1.0}, ".a"),  # a real change of a float
        ({"a": 1e-9}, {"a": 0.0}, ".a"),  # near zero: absolute 1e-12
        ({"a": [1.0]}, {"a": [1.0, 2.0]}, ".a"),  # a length
        ({"a": 2}, {"a": 3}, ".a"),  # an integer is exact
        ({"a": "R1"}, {"a": "R2"}, ".a"),  # a string is exact
        ({"a": True}, {"a": 1.0}, ".a"),  # a bool is no number
        ({"b": 1.0}, {"a": 1.0}, "keys"),
    ],
)
def test_real_differences_fail_naming_where(actual, expected, where):
    with pytest.raises(AssertionError, match=where.replace(".", r"\.")):
        assert_json_close(actual, expected)
