"""The public API of layoutmvs.geometry: every export has its per-op tester (geometry_base.BaseTester)."""

from __future__ import annotations

import importlib

import geometry_base
import pytest

import layoutmvs.geometry as geometry

TEST_MODULES = ["test_angles", "test_camera", "test_checks", "test_plane", "test_sampling", "test_se3", "test_sweep"]


def _testers() -> dict[str, type]:
    for name in TEST_MODULES:
        importlib.import_module(name)
    found = {}
    stack = list(geometry_base.BaseTester.__subclasses__())
    while stack:
        cls = stack.pop()
        stack.extend(cls.__subclasses__())
        if cls.op is not None:
            found[cls.op.__name__] = cls
    return found


def test_every_export_has_a_tester():
    missing = sorted(set(geometry.__all__) - set(_testers()))
    assert not missing, f"public ops without a BaseTester subclass: {missing}"


def test_exports_exist_and_are_documented():
    for name in geometry.__all__:
        obj = getattr(geometry, name)
        assert callable(obj) and obj.__doc__, name


def test_the_gradcheck_opt_out_needs_a_reason_and_no_stub():
    """``no_gradient`` removes ``test_gradcheck`` from collection; without a reason, or beside a stub, it is refused."""

    class Opted(geometry_base.BaseTester):
        no_gradient = "returns nothing"

    assert Opted.test_gradcheck is None
    with pytest.raises(TypeError, match="no_gradient needs a reason"):

        class Empty(geometry_base.BaseTester):
            no_gradient = " "

    with pytest.raises(TypeError, match="no_gradient needs a reason"):

        class Both(geometry_base.BaseTester):
            no_gradient = "returns nothing"

            def test_gradcheck(self, device):
                pass
