"""``layoutmvs.fusion.reconstruct``: the per-view method interface, records, depth maps and whole-scene runs."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from layoutmvs.eval.layout3d_eval import evaluate_reconstruction
from layoutmvs.formats.folder import SceneFormatError, read_scene, write_scene
from layoutmvs.formats.layout_io import read_horizonnet_json
from layoutmvs.formats.reconstruction_io import (
    range_path,
    read_reconstruction,
    read_view_range,
    record_path,
    write_summary,
    write_view,
)
from layoutmvs.formats.record_types import Reconstruction, ViewRecord
from layoutmvs.formats.scene import Panorama, Room, Scene
from layoutmvs.layout.lift import camera_height_from_room_height, layout_element_planes, layout_maps
from layoutmvs.methods import (
    ViewEstimate,
    ViewInput,
    available_methods,
    make_method,
    register_method,
    unregister_method,
)
from layoutmvs.methods.mono import MonoOptions, make_mono
from layoutmvs.methods.record_builder import estimate_to_record
from layoutmvs.pipeline.config import ConsensusConfig, ReconstructConfig
from layoutmvs.pipeline.reconstruct import reconstruct_scene, select_sources

HAS_PHOTOMETRIC = importlib.util.find_spec("layoutmvs.models.photometric") is not None


# ----------------------------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="session")
def true_layouts(scene_layouts: Path) -> Path:
    """The true 2D layouts as HorizonNet JSON files (what a user's layout tool would give; tests/conftest.py)."""
    return scene_layouts


def _assert_returned_is_written(rec: Reconstruction, out: Path, tmp: Path) -> None:
    """``reconstruct_scene`` returns the typed records it wrote: each written again (typed, or as its JSON dict
    through the types, the old path) gives the folder's bytes, and the folder read back is the same records."""
    assert rec.folder == out
    back = read_reconstruction(out)
    assert rec.ids == back.ids and [f.to_json() for f in rec.failed] == [f.to_json() for f in back.failed]
    for form, again in (("typed", rec.summary), ("dict", rec.summary.to_json())):
        d = tmp / f"summary-{form}"
        d.mkdir()
        write_summary(d, again)
        assert (d / "summary.json").read_bytes() == (out / "summary.json").read_bytes()
    for j, v in enumerate([*rec.views, *rec.failed]):
        rng = read_view_range(out, v.pano_id, v.image_size) if isinstance(v, ViewRecord) else None
        for form, again in (("typed", v), ("dict", v.to_json())):
            d = tmp / f"view-{form}-{j}"
            d.mkdir()
            write_view(d, again, rng)
            assert record_path(d, v.pano_id).read_bytes() == record_path(out, v.pano_id).read_bytes(), v.pano_id
            if rng is not None:
                assert range_path(d, v.pano_id).read_bytes() == range_path(out, v.pano_id).read_bytes()
    assert [v.to_json() for v in back.views] == [v.to_json() for v in rec.views]


def _true_heights(scene: Scene) -> dict[str, float]:
    room = scene.rooms[0]
    return {p.id: float(p.T_world_cam[2, 3] - room.floor_z) for p in scene.panoramas}


@dataclasses.dataclass(frozen=True)
class OracleOptions:
    heights: dict | None = None


def _oracle_factory(options: OracleOptions, ckpt: object = None):
    """A fake method: the true 2D layout lifted at the true camera height (the planes of the truth)."""
    heights = options.heights
    assert heights is not None

    def oracle(view: ViewInput) -> ViewEstimate:
        planes = view.layout_planes(heights[view.pano_id])
        E = planes.shape[0]
        return ViewEstimate(planes, np.ones(E, bool), np.full(E, 0.5), "oracle-test")

    return oracle


@pytest.fixture()
def oracle_method():
    register_method("oracle-test", _oracle_factory, options=OracleOptions, replace=True)
    yield "oracle-test"
    unregister_method("oracle-test")


@pytest.fixture(scope="module")
def mono_out(scene_dir: Path, true_layouts: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("mono") / "out"
    reconstruct_scene(scene_dir, out, ReconstructConfig(method="mono", layouts_dir=true_layouts), progress=False)
    return out


def _siblings(out: Path) -> list[str]:
    return sorted(p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}."))


def _view(scene: Scene, i: int = 0, layout=None) -> ViewInput:
    p = scene.panoramas[i]
    img = torch.tensor(p.image).permute(2, 0, 1).float() / 255
    src = [q for q in scene.panoramas if q is not p]
    T = torch.as_tensor(p.T_world_cam)
    T_src = torch.stack([torch.as_tensor(q.T_world_cam) for q in src])
    return ViewInput(
        pano_id=p.id,
        image=img,
        sources=torch.stack([torch.tensor(q.image).permute(2, 0, 1).float() / 255 for q in src]),
        T_src_ref=torch.linalg.inv(T_src) @ T,
        T_world_cam=T,
        layout=p.layout if layout is None else layout,
    )


# ----------------------------------------------------------------------------------------------- registry


def test_registry_lists_builtins_and_checks_options() -> None:
    assert {"mono", "mono-sp", "photometric"} <= set(available_methods())
    with pytest.raises(ValueError, match="unknown method 'nope'.*mono"):
        make_method("nope")
    with pytest.raises(ValueError, match="unknown option.*camera_height"):
        make_method("mono", height=3)
    with pytest.raises(ValueError, match="no learned weights"):
        make_method("mono", ckpt="x.safetensors")
    with pytest.raises(ValueError, match="already registered"):
        register_method("mono", make_mono)
    # a lazy "module:attribute" factory is imported only when the method is made
    register_method("mono-lazy", "layoutmvs.methods.mono:make_mono", options=MonoOptions, needs_sources=False)
    try:
        assert "mono-lazy" in available_methods()
        assert callable(make_method("mono-lazy", camera_height=2.0))
    finally:
        unregister_method("mono-lazy")
    assert "mono-lazy" not in available_methods()


def test_methods_declare_their_capabilities() -> None:
    # every built-in method follows the Method protocol; the pipeline reads these attributes, nothing else
    from layoutmvs.methods.base import FunctionMethod, Method

    for name, sources, room, height in [("mono", False, False, 64), ("mono-sp", False, True, 64)]:
        m = make_method(name)
        assert isinstance(m, Method) and m.needs_sources is sources and m.needs_room_height is room
        assert m.working_height(512) == height and m.working_height(32) == 32 and m.evidence == frozenset()
    photometric = make_method("photometric", height=128)
    assert photometric.needs_sources and photometric.evidence == {"curves", "weight"}
    assert photometric.working_height(512) == 128 and photometric.working_height(64) == 64
    # a registration that contradicts the method's own declaration is refused when it is made
    register_method("mono-wrong", "layoutmvs.methods.mono:make_mono", options=MonoOptions, needs_sources=True)
    try:
        with pytest.raises(TypeError, match="declares needs_sources=False but was registered with needs_sources=True"):
            make_method("mono-wrong")
    finally:
        unregister_method("mono-wrong")
    # a plain function (a third-party factory) runs at the input's size with the registered capabilities
    register_method("fn-method", lambda options, ckpt: lambda view: None, needs_sources=False)
    try:
        m = make_method("fn-method")
        assert isinstance(m, FunctionMethod) and not m.needs_sources and m.working_height(300) == 300
    finally:
        unregister_method("fn-method")

    # an object that claims capabilities of the wrong type is refused
    class Bad:
        name, needs_sources, needs_room_height, evidence = "bad", "yes", False, frozenset()

        def working_height(self, h):
            return h

        def __call__(self, view):
            return None

    register_method("bad-method", lambda options, ckpt: Bad())
    try:
        with pytest.raises(TypeError, match="needs_sources must be a bool"):
            make_method("bad-method")
    finally:
        unregister_method("bad-method")


def test_view_estimate_validates_and_converts() -> None:
    planes = torch.tensor([[0, 0, 1, 1.0], [0, 0, -1, 1.5], [1, 0, 0, 2], [0, 1, 0, 2], [-1, 0, 0, 2]])
    est = ViewEstimate(planes, torch.zeros(5, dtype=torch.bool), torch.zeros(5), "x")
    assert isinstance(est.planes, np.ndarray) and est.planes.dtype == np.float64
    assert est.camera_height == 1.5
    with pytest.raises(ValueError, match="estimate.measured"):
        ViewEstimate(planes, np.zeros(4, bool), np.zeros(5), "x")
    with pytest.raises(ValueError, match="estimate.planes"):
        ViewEstimate(planes[:, :3], np.zeros(5, bool), np.zeros(5), "x")
    bad = planes.clone()
    bad[2, 3] = math.nan
    with pytest.raises(ValueError, match="NaN"):
        ViewEstimate(bad, np.zeros(5, bool), np.zeros(5), "x")


# ------------------------------------------------------------------------------------------ source views


def _pano(pid: str, x: float, room: str | None) -> Panorama:
    T = np.eye(4)
    T[:3, 3] = [x, 1.0, 1.5]
    return Panorama(pid, T, room)


def test_select_sources_nearest_in_room_ties_by_id() -> None:
    panos = [
        _pano("a", 0.0, "r0"),
        _pano("c", 1.0, "r0"),  # tie with "b" at distance 1 from "a": "b" first
        _pano("b", -1.0, "r0"),
        _pano("d", 3.0, "r0"),
        _pano("e", 0.1, "r1"),  # other room: never a source of "a"
        _pano("f", 5.0, None),
        _pano("g", 6.0, None),
    ]
    scene = Scene("t", panos)
    assert select_sources(scene, 0, 2) == [2, 1]
    assert select_sources(scene, 0, 10) == [2, 1, 3]  # fewer than k: all of the room
    assert select_sources(scene, 5, 3) == [6]  # room None: one group per scene
    with pytest.raises(ValueError, match="panorama 'e': no source view"):
        select_sources(scene, 4, 1)
    with pytest.raises(ValueError, match="K >= 1"):
        select_sources(scene, 0, 0)


# ----------------------------------------------------------------------------------------------- records


def test_record_fields_and_world_planes(scene_mem: Scene) -> None:
    view = _view(scene_mem, 1)
    layout = view.layout
    planes_c = layout_element_planes(layout, 1.6)  # independent of the method
    est = make_method("mono")(view)
    assert np.allclose(est.planes, planes_c)
    rec = estimate_to_record(view, est, layout_source="file")
    json.dumps(rec, allow_nan=False)  # serialisable
    T = view.T_world_cam.numpy()
    cam_z = T[2, 3]
    assert rec["pano_id"] == "p1" and rec["method"] == "mono" and rec["layout_source"] == "file"
    assert rec["camera_height"] == pytest.approx(1.6)
    assert rec["floor_z"] == pytest.approx(cam_z - 1.6)
    assert rec["ceiling_z"] == pytest.approx(cam_z + planes_c[0, 3])
    assert rec["polygon_source"] == "walls"
    E = 2 + layout.num_corners
    assert [e["kind"] for e in rec["elements"]] == ["ceiling", "floor"] + ["wall"] * (E - 2)
    assert all(e["frame"] == "world" and e["measured"] is False and e["confidence"] == 0.0 for e in rec["elements"])
    # the 2D layout used round-trips through HorizonNet's JSON reader
    back, _ = read_horizonnet_json(rec["layout"], layout.height, layout.width)
    assert np.allclose(back.corners, layout.corners, atol=1e-9)
    # world planes: the camera-frame foot point of each plane, moved to the world, lies on the world plane
    R, t = T[:3, :3], T[:3, 3]
    for e, el in enumerate(rec["elements"]):
        n_w, d_w = np.array(el["normal"]), el["distance"]
        assert np.allclose(n_w, R @ planes_c[e, :3], atol=1e-12)
        foot_w = R @ (planes_c[e, :3] * planes_c[e, 3]) + t
        assert n_w @ foot_w == pytest.approx(d_w, abs=1e-9)
    # the floor polygon's corners lie on the floor plane and on their two walls (world frame)
    poly = np.array(rec["floor_polygon"])
    floor = rec["elements"][1]
    for x, y in poly:
        X = np.array([x, y, rec["floor_z"]])
        assert np.array(floor["normal"]) @ X == pytest.approx(floor["distance"], abs=1e-9)
        on_walls = [abs(np.array(w["normal"]) @ X - w["distance"]) < 1e-6 for w in rec["elements"][2:]]
        assert sum(on_walls) >= 2


def test_oracle_record_matches_the_true_room(scene_mem: Scene) -> None:
    room = scene_mem.rooms[0]
    heights = _true_heights(scene_mem)
    view = _view(scene_mem, 0)
    rec = estimate_to_record(view, _oracle_factory(OracleOptions(heights))(view))
    assert rec["floor_z"] == pytest.approx(room.floor_z, abs=1e-9)
    assert rec["ceiling_z"] == pytest.approx(room.ceiling_z, abs=1e-6)
    # a world point on the true floor satisfies the floor plane's equation; true corners lie on the walls
    floor = rec["elements"][1]
    X = np.array([*room.floor_polygon.mean(0), room.floor_z])
    assert np.array(floor["normal"]) @ X == pytest.approx(floor["distance"], abs=1e-9)
    for x, y in room.floor_polygon:
        X = np.array([x, y, 0.5 * (room.floor_z + room.ceiling_z)])
        dists = [abs(np.array(w["normal"]) @ X - w["distance"]) for w in rec["elements"][2:]]
        assert sorted(dists)[1] < 1e-6  # on (at least) two walls
    # the polygon is the room's (up to where it starts)
    poly = np.array(rec["floor_polygon"])
    assert len(poly) == len(room.floor_polygon)
    for c in room.floor_polygon:
        assert np.min(np.linalg.norm(poly - c, axis=1)) < 1e-6


def test_record_rejects_planes_that_do_not_fit(scene_mem: Scene) -> None:
    view = _view(scene_mem, 0)
    est = make_method("mono")(view)
    few = ViewEstimate(est.planes[:-1], est.measured[:-1], est.confidence[:-1], "x")
    with pytest.raises(ValueError, match="planes for a layout of"):
        estimate_to_record(view, few)
    neg = ViewEstimate(est.planes * np.array([1, 1, 1, -1.0]), est.measured, est.confidence, "x")
    with pytest.raises(ValueError, match="must be positive"):
        estimate_to_record(view, neg)


def test_record_falls_back_to_the_layout_polygon(scene_mem: Scene) -> None:
    view = _view(scene_mem, 0)
    est = make_method("mono")(view)
    planes = est.planes.copy()
    planes[2, 3] *= 40.0  # one wall far away: consecutive walls no longer make a simple polygon
    rec = estimate_to_record(view, ViewEstimate(planes, est.measured, est.confidence, "x"))
    assert rec["polygon_source"] == "layout"
    from layoutmvs.layout.lift import layout_to_room

    lifted = layout_to_room(view.layout, 1.6)
    T = view.T_world_cam.numpy()
    want = lifted.polygon_xy @ T[:2, :2].T + T[:2, 3]
    assert np.allclose(np.array(rec["floor_polygon"]), want)


# ----------------------------------------------------------------------------------------------- scenes


def test_scene_run_writes_records_and_depth(mono_out: Path, scene_mem: Scene) -> None:
    names = sorted(p.relative_to(mono_out).as_posix() for p in mono_out.rglob("*") if p.is_file())
    ids = [p.id for p in scene_mem.panoramas]
    per_view = [f"views/{i}.json" for i in ids] + [f"views/{i}.layout_depth.png" for i in ids]
    assert names == sorted(per_view + ["summary.json", ".layoutmvs-output.json"])
    manifest = json.loads((mono_out / ".layoutmvs-output.json").read_text())
    assert manifest["layoutmvs_output"] == "reconstruction" and manifest["files"] == sorted(per_view + ["summary.json"])
    assert _siblings(mono_out) == []
    summary = json.loads((mono_out / "summary.json").read_text())
    assert summary["method"] == "mono" and summary["seed"] == 0 and summary["sources"] == 3
    assert [p["id"] for p in summary["panoramas"]] == ids
    assert all(p["camera_height"] == 1.6 and p["layout_source"] == "file" for p in summary["panoramas"])
    assert all(p["source_ids"] == [] for p in summary["panoramas"])  # mono uses no source view
    assert {"total_s", "setup_s", "s_per_view"} <= set(summary["timings"])
    # the depth PNG (mm) is d / (n . b) per pixel centre, computed here from DESIGN.md's bearing formula
    for p in scene_mem.panoramas:
        layout = p.layout
        planes = layout_element_planes(layout, 1.6)
        _, index = layout_maps(layout)
        index = index.numpy()
        H, W = index.shape
        v, u = np.meshgrid(np.arange(H) + 0.5, np.arange(W) + 0.5, indexing="ij")
        theta, phi = np.pi * (1 - 2 * u / W), np.pi * (0.5 - v / H)
        b = np.stack([np.cos(phi) * np.cos(theta), np.cos(phi) * np.sin(theta), np.sin(phi)], -1)
        pl = planes[np.clip(index, 0, None)]
        want = np.where(index >= 0, pl[..., 3] / np.einsum("hwc,hwc->hw", pl[..., :3], b), 0.0)
        want_mm = np.rint(want * 1000)
        got = np.asarray(Image.open(range_path(mono_out, p.id))).astype(np.float64)
        assert got.shape == (64, 128) == p.image.shape[:2]
        assert np.abs(got - want_mm).max() <= 1.0  # rounding ties only
        assert (got == want_mm).mean() > 0.999
        rec = json.loads((record_path(mono_out, p.id)).read_text())
        assert rec["camera_height"] == 1.6 and rec["layout_source"] == "file"


def test_same_seed_same_bytes(mono_out: Path, scene_dir: Path, true_layouts: Path, tmp_path: Path) -> None:
    out = tmp_path / "again"
    reconstruct_scene(
        scene_dir, out, ReconstructConfig(method="mono", layouts_dir=true_layouts, seed=0), progress=False
    )
    files = sorted(f.relative_to(mono_out) for f in mono_out.rglob("*") if f.is_file())
    assert len(files) == 8
    for f in files:
        if f.name != "summary.json":
            assert (out / f).read_bytes() == (mono_out / f).read_bytes(), f.name
    a = json.loads((mono_out / "summary.json").read_text())
    b = json.loads((out / "summary.json").read_text())
    a.pop("timings"), b.pop("timings")
    for s in (a, b):
        for p in s["panoramas"]:
            p.pop("seconds")
    a.pop("layouts_dir"), b.pop("layouts_dir")
    assert a == b


def test_oracle_predictions_evaluate_as_perfect(
    scene_dir: Path, scene_mem: Scene, true_layouts: Path, tmp_path: Path, oracle_method: str
) -> None:
    out = tmp_path / "oracle"
    heights = _true_heights(scene_mem)
    reconstruct_scene(
        scene_dir,
        out,
        ReconstructConfig(method=oracle_method, layouts_dir=true_layouts, options={"heights": heights}),
        progress=False,
    )
    res = evaluate_reconstruction(out, scene_dir)
    m = res["mean"]
    assert res["method"] == oracle_method and res["count"] == 3
    assert m["depth_rmse"] < 0.01
    assert m["scale_error"] < 1e-6
    assert m["iou_2d"] > 0.999 and m["iou_3d"] > 0.999
    assert m["delta1"] > 0.999
    assert m["coherency"] < 0.02
    # mono on the same layouts: the scale error is |1.6 m - true height| exactly
    mono = tmp_path / "mono"
    reconstruct_scene(scene_dir, mono, ReconstructConfig(method="mono", layouts_dir=true_layouts), progress=False)
    res_mono = evaluate_reconstruction(mono, scene_dir)
    for row in res_mono["panoramas"]:
        assert row["scale_error"] == pytest.approx(abs(1.6 - heights[row["pano_id"]]), abs=1e-9)
    assert res_mono["mean"]["depth_rmse"] > m["depth_rmse"]


def test_layout_network_and_mono_sp(scene_dir: Path, scene_mem: Scene, true_layouts: Path, tmp_path: Path) -> None:
    """Without --layouts the shipped layout network predicts the layouts; mono-sp uses its room height."""
    layouts = tmp_path / "some"
    layouts.mkdir()
    shutil.copy(true_layouts / "p0.json", layouts / "p0.json")  # p0 from a file, p1 / p2 predicted
    out = tmp_path / "sp"
    summary = reconstruct_scene(
        scene_dir, out, ReconstructConfig(method="mono-sp", layouts_dir=layouts), progress=False
    ).summary.to_json()
    assert [p["layout_source"] for p in summary["panoramas"]] == ["file", "network", "network"]
    for p in summary["panoramas"]:
        rec = json.loads((record_path(out, p["id"])).read_text())
        layout, _ = read_horizonnet_json(rec["layout"], 64, 128)
        room_h = rec["method_info"]["room_height"]
        assert 1.0 < room_h < 6.0
        assert rec["camera_height"] == pytest.approx(camera_height_from_room_height(layout, room_h), rel=1e-6)
    p0 = json.loads((record_path(out, "p0")).read_text())
    back, _ = read_horizonnet_json(p0["layout"], 64, 128)
    assert np.allclose(back.corners, scene_mem.panoramas[0].layout.corners, atol=1e-9)


def test_mono_sp_without_room_height_names_it(scene_mem: Scene) -> None:
    with pytest.raises(ValueError, match="room_height"):
        make_method("mono-sp")(_view(scene_mem, 0))


@pytest.mark.skipif(not HAS_PHOTOMETRIC, reason="layoutmvs.models.photometric (helper A) is not written yet")
def test_photometric_runs_end_to_end(scene_dir: Path, scene_mem: Scene, true_layouts: Path, tmp_path: Path) -> None:
    out = tmp_path / "photo"
    rec = reconstruct_scene(
        scene_dir,
        out,
        ReconstructConfig(
            method="photometric",
            layouts_dir=true_layouts,
            options={"height": 32, "num_hypotheses": 16, "refine_hypotheses": 4},
        ),
        progress=False,
    )
    _assert_returned_is_written(rec, out, tmp_path)  # the room solve's element fields too
    summary = rec.summary.to_json()
    assert summary["options"] == {"height": 32, "num_hypotheses": 16, "refine_hypotheses": 4}
    for p in summary["panoramas"]:
        rec = json.loads((record_path(out, p["id"])).read_text())
        assert math.isfinite(rec["camera_height"]) and rec["camera_height"] > 0
        assert all(math.isfinite(e["distance"]) for e in rec["elements"])
        assert rec["method"] == "photometric" and rec["method_info"]["working_height"] == 32
        depth = np.asarray(Image.open(range_path(out, p["id"])))
        assert depth.shape == (64, 128) and (depth > 0).mean() > 0.99


# -------------------------------------------------------------------------------------------- bad inputs


def _copy_scene(scene_dir: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "scene"
    shutil.copytree(scene_dir, dst)
    return dst


def _assert_fails(tmp_path: Path, exc: type[Exception], match: str, scene: Path, **kwargs) -> None:
    out = tmp_path / "out"
    kwargs.setdefault("method", "mono")
    names = {f.name for f in dataclasses.fields(ReconstructConfig)}
    options = {k: kwargs.pop(k) for k in list(kwargs) if k not in names}  # the rest are the method's options
    with pytest.raises(exc, match=match):
        reconstruct_scene(scene, out, ReconstructConfig(**kwargs, options=options), progress=False)
    assert not out.exists()
    assert _siblings(out) == []


def test_no_source_view(scene_mem: Scene, tmp_path: Path, true_layouts: Path) -> None:
    room = scene_mem.rooms[0]
    panos = [Panorama(p.id, p.T_world_cam, "r1" if p.id == "p2" else "r0", p.image) for p in scene_mem.panoramas]
    lonely = Scene("lonely", panos, [room, Room("r1", room.floor_z, room.ceiling_z, room.floor_polygon)])
    scene = write_scene(lonely, tmp_path / "lonely")
    # a multi-view method reconstructs the lonely panorama from its 2D layout at the others' median camera height
    ph = reconstruct_scene(
        scene, tmp_path / "ph", ReconstructConfig(method="photometric", layouts_dir=true_layouts), progress=False
    )
    by = {r.pano_id: r for r in ph.views}
    info = by["p2"].method_info
    assert info["fallback"] == "mono"
    assert info["fallback_reason"] == "it is the only panorama of room 'r1': no source view"
    assert info["camera_height_source"] == "median_of_views" and info["camera_height_views"] == 2
    assert by["p2"].source_ids == () and not any(e.measured for e in by["p2"].elements)
    assert any("'p2': it is the only panorama of room 'r1'" in w for w in ph.summary.warnings)
    # without the floor consensus the others keep their own heights: p2's is their median (of two: their mean)
    cfg = ReconstructConfig(method="photometric", layouts_dir=true_layouts, consensus=ConsensusConfig(enabled=False))
    alone = {r.pano_id: r for r in reconstruct_scene(scene, tmp_path / "ph1", cfg, progress=False).views}
    h = 0.5 * (alone["p0"].camera_height + alone["p1"].camera_height)
    assert alone["p2"].camera_height == pytest.approx(h, abs=1e-9) and abs(h - 1.6) > 1e-3
    true_h = float(scene_mem.panoramas[2].T_world_cam[2, 3]) - room.floor_z
    assert abs(by["p2"].camera_height - true_h) < abs(1.6 - true_h)  # nearer the truth than the fixed 1.6 m
    # methods that need no source reconstruct a lonely panorama (and single-panorama scenes)
    out = tmp_path / "mono"
    summary = reconstruct_scene(
        scene, out, ReconstructConfig(method="mono", layouts_dir=true_layouts), progress=False
    ).summary.to_json()
    assert [p["id"] for p in summary["panoramas"]] == ["p0", "p1", "p2"] and summary["panoramas"][2]["source_ids"] == []


def test_layout_for_unknown_panorama(scene_dir: Path, true_layouts: Path, tmp_path: Path) -> None:
    d = tmp_path / "lay"
    shutil.copytree(true_layouts, d)
    shutil.copy(d / "p0.json", d / "p9.json")
    _assert_fails(tmp_path, ValueError, r"p9\.json: layout file for an unknown panorama 'p9'", scene_dir, layouts_dir=d)


@pytest.mark.parametrize(
    "text, match",
    [("{not json", "not valid JSON"), ('{"uv": [[0.1, 0.3], [0.1, 0.7], [0.5, 0.3]]}', "odd number of points")],
)
def test_malformed_layout(scene_dir: Path, true_layouts: Path, tmp_path: Path, text: str, match: str) -> None:
    d = tmp_path / "lay"
    shutil.copytree(true_layouts, d)
    (d / "p1.json").write_text(text)
    _assert_fails(tmp_path, ValueError, rf"p1\.json: .*{match}", scene_dir, layouts_dir=d)


def test_non_2to1_image(scene_dir: Path, tmp_path: Path, true_layouts: Path) -> None:
    scene = _copy_scene(scene_dir, tmp_path)
    Image.fromarray(np.zeros((64, 100, 3), np.uint8)).save(scene / "rgb" / "p1.png")
    _assert_fails(tmp_path, SceneFormatError, r"rgb/p1\.png: .*2:1, got 100x64", scene, layouts_dir=true_layouts)


def test_other_bad_inputs(scene_dir: Path, tmp_path: Path, true_layouts: Path) -> None:
    _assert_fails(tmp_path, ValueError, "unknown method 'nope'; choose one of", scene_dir, method="nope")
    _assert_fails(tmp_path, FileNotFoundError, "no such folder", tmp_path / "missing")
    _assert_fails(tmp_path, FileNotFoundError, "--layouts", scene_dir, layouts_dir=tmp_path / "nolayouts")
    _assert_fails(tmp_path, ValueError, "unknown option", scene_dir, layouts_dir=true_layouts, height=3)
    _assert_fails(tmp_path, ValueError, r"sources: expected an integer in \[1, 64\]", scene_dir, sources=0)
    tilted = _copy_scene(scene_dir, tmp_path)
    meta = json.loads((tilted / "scene.json").read_text())
    c, s = math.cos(0.1), math.sin(0.1)  # a roll about x: not gravity-aligned
    R = np.array(meta["panoramas"][1]["T_world_cam"])[:3, :3] @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    for i in range(3):
        meta["panoramas"][1]["T_world_cam"][i][:3] = R[i].tolist()
    (tilted / "scene.json").write_text(json.dumps(meta))
    _assert_fails(tmp_path, ValueError, "panorama 'p1'.*gravity-aligned", tilted, layouts_dir=true_layouts)


def test_out_dir_rules(scene_dir: Path, tmp_path: Path, true_layouts: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()  # an empty folder is fine
    reconstruct_scene(scene_dir, out, ReconstructConfig(method="mono", layouts_dir=true_layouts), progress=False)
    with pytest.raises(FileExistsError, match="not empty"):
        reconstruct_scene(scene_dir, out, ReconstructConfig(method="mono", layouts_dir=true_layouts), progress=False)
    reconstruct_scene(
        scene_dir,
        out,
        ReconstructConfig(method="mono", layouts_dir=true_layouts, overwrite=True, options={"camera_height": 1.2}),
        progress=False,
    )
    assert json.loads((record_path(out, "p0")).read_text())["camera_height"] == 1.2
    assert json.loads((out / "summary.json").read_text())["options"] == {"camera_height": 1.2}
    other = tmp_path / "other"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="refusing"):
        reconstruct_scene(
            scene_dir, other, ReconstructConfig(method="mono", layouts_dir=true_layouts, overwrite=True), progress=False
        )
    assert (other / "keep.txt").read_text() == "mine"


def _flaky_factory(options: object = None, ckpt: object = None):
    mono = make_method("mono")

    def flaky(view: ViewInput) -> ViewEstimate:
        if view.pano_id == "p2":
            raise ValueError("panorama 'p2': boom")
        return mono(view)

    return flaky


def test_failure_mid_run_leaves_nothing_when_strict(scene_dir: Path, tmp_path: Path, true_layouts: Path) -> None:
    register_method("flaky-test", _flaky_factory)
    try:
        _assert_fails(
            tmp_path, ValueError, "boom", scene_dir, method="flaky-test", layouts_dir=true_layouts, strict=True
        )
    finally:
        unregister_method("flaky-test")


def test_one_failing_view_does_not_lose_the_others(scene_dir: Path, tmp_path: Path, true_layouts: Path) -> None:
    register_method("flaky-test", _flaky_factory)
    try:
        out = tmp_path / "partial"
        rec = reconstruct_scene(
            scene_dir, out, ReconstructConfig(method="flaky-test", layouts_dir=true_layouts), progress=False
        )
    finally:
        unregister_method("flaky-test")
    _assert_returned_is_written(rec, out, tmp_path)
    assert [f.pano_id for f in rec.failed] == ["p2"] and rec.ids == ["p0", "p1"]
    summary = rec.summary.to_json()
    assert [p["id"] for p in summary["panoramas"]] == ["p0", "p1"]
    assert summary["failed"] == [{"id": "p2", "error": "panorama 'p2': boom"}]
    assert json.loads(record_path(out, "p2").read_text())["status"] == "failed"
    assert record_path(out, "p0").is_file() and range_path(out, "p1").is_file() and not range_path(out, "p2").exists()
    records = read_reconstruction(out).views
    assert [r.pano_id for r in records] == ["p0", "p1"]


def test_reads_the_scene_written_by_the_generator(scene_dir: Path) -> None:
    """The fixture scene is what the other tests assume: 3 panoramas of one room, 64 x 128."""
    scene = read_scene(scene_dir, load_images=False)
    assert [p.id for p in scene.panoramas] == ["p0", "p1", "p2"] and len(scene.rooms) == 1


def test_layout_predictor_with_test_time_augmentation(scene_mem: Scene) -> None:
    from layoutmvs.layout.lift import layout_to_room
    from layoutmvs.systems.layout_predict import LayoutPredictor

    img = scene_mem.panoramas[0].image
    plain, tta = LayoutPredictor(), LayoutPredictor(tta=True)
    (lay0, rh0), (lay1, rh1) = plain(img), tta(img)
    assert (lay1.height, lay1.width) == img.shape[:2] and lay1.num_corners >= 4
    layout_to_room(lay1, 1.0)  # a liftable layout
    assert rh0 is not None and rh1 is not None and abs(rh1 - rh0) < 0.5
    # the augmented passes changed the estimate: the layout (the room height comes from globally pooled
    # features, which a yaw roll and a mirror can leave unchanged to the last bit)
    assert lay0.corners.shape != lay1.corners.shape or not np.allclose(lay0.corners, lay1.corners)


def test_third_party_methods_come_from_entry_points(monkeypatch: pytest.MonkeyPatch) -> None:
    """A package's entry point in the group ``layoutmvs.methods`` registers its method; a broken one is skipped."""
    import importlib.metadata as md
    import sys
    import types

    from layoutmvs.methods import registry
    from layoutmvs.methods.registry import ENTRY_POINT_GROUP, MethodSpec

    plugin = types.ModuleType("fake_plugin")
    plugin.SPEC = MethodSpec(
        "plugin-mono", "layoutmvs.methods.mono:make_mono", options=MonoOptions, needs_sources=False
    )
    monkeypatch.setitem(sys.modules, "fake_plugin", plugin)
    eps = [
        md.EntryPoint("plugin-mono", "fake_plugin:SPEC", ENTRY_POINT_GROUP),
        md.EntryPoint("broken", "fake_plugin:NOPE", ENTRY_POINT_GROUP),
    ]
    monkeypatch.setattr(md, "entry_points", lambda group=None: eps if group == ENTRY_POINT_GROUP else [])
    monkeypatch.setattr(registry, "_ENTRY_POINTS_LOADED", False)
    try:
        with pytest.warns(UserWarning, match="skipping method entry point 'broken'"):
            names = available_methods()
        assert "plugin-mono" in names and "broken" not in names
        assert callable(make_method("plugin-mono", camera_height=2.0))
    finally:
        registry._REGISTRY.pop("plugin-mono", None)
