"""FuseConfig: the fusion's settings, frozen and checked at construction (one ValueError naming the setting)."""

from __future__ import annotations

import dataclasses

import pytest

from layoutmvs.fusion.config import FuseConfig
from layoutmvs.fusion.fuse import check_fusion_options, fuse_records


def test_fuse_records_takes_the_config_and_is_frozen() -> None:
    import inspect

    params = inspect.signature(fuse_records).parameters
    assert list(params) == ["records", "config", "options"]  # no second copy of the defaults (test_fuse checks use)
    with pytest.raises(dataclasses.FrozenInstanceError):
        FuseConfig().tol = 1.0  # type: ignore[misc]


@pytest.mark.parametrize(
    ("settings", "name"),
    [
        ({"tol": -0.1}, "tol"),
        ({"tol": float("nan")}, "tol"),
        ({"tol": True}, "tol"),
        ({"min_overlap": "0.3"}, "min_overlap"),
        ({"angle_tol": 90.0}, "angle_tol"),
        ({"room_vote": 1.0}, "room_vote"),
        ({"inferred_weight": 0.0}, "inferred_weight"),
        ({"mode": "rooms"}, "mode"),
    ],
)
def test_a_bad_setting_is_one_line_naming_it(settings: dict, name: str) -> None:
    with pytest.raises(ValueError, match=rf"^{name}: expected"):
        FuseConfig(**settings)
    with pytest.raises(ValueError, match=rf"^{name}: expected"):
        check_fusion_options(**settings)


def test_an_unknown_option_lists_the_known_ones_and_the_plan_s() -> None:
    with pytest.raises(ValueError, match=r"\['tolerance'\]: unknown; known: tol, angle_tol.*room_vote, manhattan"):
        check_fusion_options(tolerance=0.1)
    check_fusion_options(mode="room", tol=0.3, manhattan=True)  # the plan's options pass to the plan's check
