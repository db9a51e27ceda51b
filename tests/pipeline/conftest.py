"""Fixtures of the registration tests (tests/pipeline/test_register*.py): two rooms of two views each."""

from __future__ import annotations

import pytest
from register_fixtures import TWO_VIEWS

from layoutmvs.synthetic.generate import generate_scene


@pytest.fixture(scope="module")
def pair_scene():
    """Two views of one textured room."""
    return generate_scene(0, 0, TWO_VIEWS)


@pytest.fixture(scope="module")
def other_scene():
    """Two views of another room."""
    return generate_scene(0, 1, TWO_VIEWS)
