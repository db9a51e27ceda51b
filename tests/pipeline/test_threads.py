"""The tour's thread cap: the cores this process may use (affinity, a cgroup's CPU quota)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from layoutmvs.pipeline import config as config_module
from layoutmvs.pipeline.config import cgroup_cpu_quota, usable_cores


@pytest.mark.parametrize(
    ("text", "want"),
    [("200000 100000\n", 2), ("150000 100000", 2), ("50000 100000", 1), ("max 100000\n", None), ("junk", None)],
)
def test_cgroup_v2_quota_in_whole_cores(tmp_path: Path, text: str, want: int | None) -> None:
    (tmp_path / "cpu.max").write_text(text)
    assert cgroup_cpu_quota(tmp_path) == want


def test_cgroup_v1_quota_and_none(tmp_path: Path) -> None:
    assert cgroup_cpu_quota(tmp_path) is None  # no cgroup files: no quota
    (tmp_path / "cpu").mkdir()
    (tmp_path / "cpu" / "cpu.cfs_quota_us").write_text("300000\n")
    (tmp_path / "cpu" / "cpu.cfs_period_us").write_text("100000\n")
    assert cgroup_cpu_quota(tmp_path) == 3
    (tmp_path / "cpu" / "cpu.cfs_quota_us").write_text("-1\n")
    assert cgroup_cpu_quota(tmp_path) is None


def test_usable_cores_is_the_affinity_capped_by_the_quota(monkeypatch) -> None:
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    monkeypatch.setattr(config_module, "cgroup_cpu_quota", lambda: None)
    assert usable_cores() == affinity
    monkeypatch.setattr(config_module, "cgroup_cpu_quota", lambda: 1)
    assert usable_cores() == 1
    monkeypatch.setattr(config_module, "cgroup_cpu_quota", lambda: 10_000)
    assert usable_cores() == affinity


def test_the_tour_caps_torchs_threads_and_restores_them(monkeypatch, tmp_path: Path) -> None:
    import torch

    from layoutmvs.pipeline import tour as tour_module

    seen = []
    monkeypatch.setattr(tour_module, "usable_cores", lambda: 1)
    monkeypatch.setattr(tour_module, "_run_tour_locked", lambda *a: seen.append(torch.get_num_threads()) or {})
    monkeypatch.setattr(tour_module, "_pose_source", lambda *a: ("poses", None))
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        tour_module.run_tour(tmp_path / "panos", tmp_path / "poses.json", tmp_path / "out")
        assert seen == [1] and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
