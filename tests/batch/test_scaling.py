"""The fusion and the floor consensus at the scale of a tour: the same results as the pairwise code they replace,
and ``layoutmvs bench fuse``.

``data/fusion_golden.json`` holds the outputs of ``fuse_records`` and ``floor_consensus`` computed by the code
before the scaling change (every pair of views compared for the rooms, every cluster for each element,
every evidence item with every other in the consensus) on a 48-view synthetic tour and variants of it
(rooms given, one storey, two storeys with outliers, exact ties); they must come out the same: floats within a
relative 1e-9 (absolute 1e-12 near zero), since another CPU or BLAS sums in another order; ids, counts and every
discrete choice exactly.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from batch_helpers import run_cli
from support import assert_json_close

from layoutmvs.bench.fuse import synthetic_tour
from layoutmvs.fusion.fuse import fuse_records
from layoutmvs.pipeline import consensus
from layoutmvs.pipeline.consensus import floor_consensus

GOLDEN = json.loads((Path(__file__).parent / "data" / "fusion_golden.json").read_text())


def _fused_digest(res) -> dict:
    return {
        "scene": res.scene,
        "records": [
            {
                "id": r.pano_id,
                "camera_height": r.camera_height,
                "floor_z": r.floor_z,
                "ceiling_z": r.ceiling_z,
                "fusion": r.fusion,
                "floor_polygon": [list(map(float, p)) for p in r.floor_polygon],
            }
            for r in res.records
        ],
        "ranges_sum": [float(np.sum(x)) for x in res.layout_ranges],
    }


def _variants(cviews: list) -> dict[str, list]:
    out = {"storey": cviews, "rooms": [dataclasses.replace(v, room=f"r{i // 4}") for i, v in enumerate(cviews)]}
    ties = [dataclasses.replace(v, curves={}, cam_z=1.5, planes=v.planes.copy()) for v in cviews]
    for v in ties:
        v.planes[1, 3], v.planes[0, 3] = 1.5, 1.2
    out["ties"] = [dataclasses.replace(v, confidence=np.ones_like(v.confidence)) for v in ties]
    two = []
    for i, v in enumerate(cviews):
        planes = v.planes.copy()
        if i % 7 == 0:
            planes[1, 3] *= 1.3
        two.append(dataclasses.replace(v, cam_z=v.cam_z + (3.0 if i % 2 else 0.0), planes=planes))
    out["two_storeys"] = two
    return out


def _json(obj):
    return json.loads(json.dumps(obj, sort_keys=True))


def test_fusion_gives_the_pairwise_code_s_results() -> None:
    records, _, _ = synthetic_tour(48, 4, 32, seed=5)
    assert_json_close(_json(_fused_digest(fuse_records(records))), GOLDEN["fuse_default"])
    assert_json_close(_json(_fused_digest(fuse_records(records, room_overlap=0.0))), GOLDEN["fuse_overlap0"])
    res = fuse_records(records, room_vote=0.5, mode="room", tol=0.05)
    assert_json_close(_json(_fused_digest(res)), GOLDEN["fuse_vote_room"])
    assert len(res.scene["rooms"]) == 12  # the tour's 12 box rooms, apart


def test_consensus_gives_the_pairwise_code_s_results() -> None:
    _, cviews, _ = synthetic_tour(48, 4, 32, seed=5)
    for name, views in _variants(cviews).items():
        for tol in (0.05, 0.02):
            got = _json(floor_consensus(views, tol=tol))
            assert_json_close(got, GOLDEN[f"consensus_{name}_{tol}"], where=f"{name}_{tol}")


def _pairwise_winner(z, w, cam, tol) -> int:
    """The old loop: every item against every other, first of the largest (count, summed weight)."""
    best, best_key = None, None
    for i, c in enumerate(z):
        agree = [j for j in range(len(z)) if abs(z[j] - c) <= tol * max(abs(cam[j] - c), 1e-6)]
        key = (len(agree), sum(w[j] for j in agree))
        if best_key is None or key > best_key:
            best, best_key = i, key
    return best


@pytest.mark.parametrize("seed", range(12))
def test_best_candidate_is_the_pairwise_winner(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 150))
    spread = [0.0, 0.01, 0.4, 3.0][seed % 4]
    cam = 1.5 + rng.uniform(-spread, spread, n)
    z = cam - rng.choice([1.5, 1.45, 1.6], n) + rng.normal(0, 0.03, n)
    if seed % 3 == 0:
        z = np.round(z, 1)  # many exact ties
    w = rng.choice([0.0, 0.5, 1.0], n) if seed % 2 else rng.random(n)
    for tol in (0.05, 0.01, 0.3):
        winner = consensus._best_candidate(z, w, cam, tol)  # the function under test
        old = _pairwise_winner(z.tolist(), w.tolist(), cam.tolist(), tol)
        assert z[winner] == z[old] or winner == old


def test_bench_fuse_prints_times_and_memory(capsys: pytest.CaptureFixture[str]) -> None:
    code, stdout, _ = run_cli(["bench", "fuse", "--views", "30", "--views-per-room", "3"], capsys)
    data = json.loads(stdout)
    assert code == 0 and data["views"] == 30 and data["rooms"] == 10 and data["fused_rooms"] == 10
    assert data["consensus_groups"] == 1 and data["threads"] == 1
    assert set(data["seconds"]) == {"build", "fuse", "consensus", "total"} and data["seconds"]["fuse"] > 0
    assert data["peak_rss_mb"]["after_consensus"] >= data["peak_rss_mb"]["after_build"] > 0
    # one storey of 30 views standing on floors 1.4 - 1.7 m below their cameras, the floor at z = 0
    assert data["floor_z"][0] == pytest.approx(0.0, abs=0.05)
    code, _, err = run_cli(["bench", "fuse", "--views", "0"], capsys)
    assert code == 2 and err.count("\n") == 1 and "--views" in err
