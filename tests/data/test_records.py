"""``layoutmvs.formats.reconstruction_io`` / ``record_types``: the typed records of a reconstruction folder.

On real pipeline output (a tiny generated scene reconstructed with ``--method mono``, and its fusion):
JSON -> :class:`ViewRecord` / :class:`ReconstructionSummary` -> JSON gives the same bytes; keys the types do
not know are kept and written back verbatim; every malformed record is one ``ValueError`` naming the file
and the field; a failed panorama is a :class:`FailedView`; fuse reads the records by attribute and gives
the same records for typed and dict input.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from layoutmvs.formats.folder import write_scene
from layoutmvs.formats.layout_io import write_horizonnet_json
from layoutmvs.formats.reconstruction_io import (
    read_reconstruction,
    read_view,
    record_path,
    write_json,
    write_summary,
    write_view,
)
from layoutmvs.formats.record_types import ElementRecord, FailedView, Reconstruction, ReconstructionSummary, ViewRecord
from layoutmvs.fusion.fuse import fuse_reconstruction, fuse_records
from layoutmvs.pipeline.config import ReconstructConfig
from layoutmvs.pipeline.reconstruct import reconstruct_scene

#: Element keys the room solve adds (kept in ``ElementRecord.extra``).
ROOM_SOLVE_KEYS = {"prior_distance": 1.5, "measured_distance": 1.52, "views_used": ["p0"], "sharpness": None}


def _dumps(obj: Any) -> str:
    return json.dumps(obj, indent=2, ensure_ascii=True, allow_nan=False) + "\n"


@pytest.fixture(scope="module")
def base(scene_mem: Any, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``scene/``, ``layouts/``, ``pred/`` (reconstruct --method mono) and ``fused/`` (fuse --mode elements)."""
    root = tmp_path_factory.mktemp("records")
    scene = scene_mem  # the session's tiny scene (tests/conftest.py): seed 0, scene 0 of support.tiny_config()
    write_scene(scene, root / "scene")
    (root / "layouts").mkdir()
    for p in scene.panoramas:
        write_horizonnet_json(p.layout, root / "layouts" / f"{p.id}.json")
    config = ReconstructConfig(method="mono", layouts_dir=str(root / "layouts"))
    reconstruct_scene(root / "scene", root / "pred", config, progress=False)
    fuse_reconstruction(root / "pred", root / "fused", tol=0.15)
    return root


@pytest.fixture
def pred(base: Path, tmp_path: Path) -> Path:
    """A copy of the module's reconstruction to change."""
    return Path(shutil.copytree(base / "pred", tmp_path / "pred"))


def _record(base: Path, pid: str = "p0") -> dict[str, Any]:
    return json.loads(record_path(base / "pred", pid).read_text())


# ---------------------------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("folder", ["pred", "fused"])
def test_every_file_round_trips_byte_for_byte(base: Path, folder: str) -> None:
    files = sorted((base / folder / "views").glob("*.json"))
    assert len(files) == 3
    for f in files:
        text = f.read_text()
        rec = ViewRecord.from_json(json.loads(text), str(f))
        assert _dumps(rec.to_json()) == text, f
    text = (base / folder / "summary.json").read_text()
    summary = ReconstructionSummary.from_json(json.loads(text), "summary.json")
    assert _dumps(summary.to_json()) == text


def test_the_writer_writes_the_same_bytes_for_a_dict_and_a_record(base: Path, tmp_path: Path) -> None:
    rng = np.full((64, 128), 2.0)
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    for pid in ("p0", "p1", "p2"):
        data = _record(base, pid)
        written = write_view(tmp_path / "a", data, rng)  # the pipeline's dict, read through the type
        assert isinstance(written, ViewRecord) and written.pano_id == pid
        write_view(tmp_path / "b", ViewRecord.from_json(data, "x"), rng)
        for d in ("a", "b"):
            assert record_path(tmp_path / d, pid).read_bytes() == record_path(base / "pred", pid).read_bytes()
    (tmp_path / "s").mkdir()
    write_summary(tmp_path / "s", json.loads((base / "pred" / "summary.json").read_text()))
    assert (tmp_path / "s" / "summary.json").read_bytes() == (base / "pred" / "summary.json").read_bytes()


def test_reading_a_folder_gives_typed_records(base: Path) -> None:
    recon = read_reconstruction(base / "fused")
    assert isinstance(recon, Reconstruction) and recon.folder == base / "fused"
    assert recon.ids == ["p0", "p1", "p2"] == recon.summary.panorama_ids and recon.failed == []
    assert recon.method == "mono+fusion" and recon.summary.fusion is not None
    assert recon.summary.source_reconstruction == str(base / "pred")
    v = recon.view("p1")
    assert v.image_size == (64, 128) and (v.height, v.width) == (64, 128)
    assert v.floor_polygon.shape[1] == 2 and v.T_world_cam.shape == (4, 4)
    assert [e.kind for e in v.elements[:3]] == ["ceiling", "floor", "wall"]
    assert all(isinstance(e, ElementRecord) and e.frame == "world" for e in v.elements)
    assert v.fusion is not None and len(v.fusion["fused"]) == len(v.elements)
    # the camera distances: d - n . t; the floor's is the camera height, the ceiling's ceiling_z - z
    d = v.camera_distances()
    assert d[1] == pytest.approx(v.camera_height) and d[0] == pytest.approx(v.ceiling_z - v.position[2])
    assert v.elements[1].camera_distance(v.position) == pytest.approx(d[1])
    assert v.layout_2d().num_corners == len(v.elements) - 2
    with pytest.raises(KeyError):
        recon.view("p9")


def test_a_summary_keeps_its_key_order_and_new_keys_come_last(base: Path) -> None:
    data = json.loads((base / "pred" / "summary.json").read_text())
    data = {"zzz_first": 1, **data}  # an unknown key, first
    s = ReconstructionSummary.from_json(data, "summary.json")
    assert s.extra["zzz_first"] == 1 and list(s.to_json()) == list(data)
    fused = replace(s, method="mono+fusion", fusion={"rooms": 1}, source_reconstruction="pred")
    out = fused.to_json()
    assert list(out) == [*data, "fusion", "source_reconstruction"]  # as {**summary, "fusion": ..., ...}
    assert out["method"] == "mono+fusion" and list(out).index("method") == list(data).index("method")


# ---------------------------------------------------------------------------------------------- unknown keys


def test_unknown_element_and_record_keys_are_kept_verbatim(base: Path, tmp_path: Path) -> None:
    data = _record(base)
    for el in data["elements"]:
        el.update(ROOM_SOLVE_KEYS, moved=False)
    data["zz_added"] = {"room": "room0", "applied": True}
    rec = ViewRecord.from_json(data, "p0.json")
    assert dict(rec.elements[2].extra).items() >= {**ROOM_SOLVE_KEYS, "moved": False}.items()
    assert rec.extra["zz_added"] == {"room": "room0", "applied": True}
    assert rec.to_json() == data and _dumps(rec.to_json()) == _dumps(data)
    # written through the one writer and read back: the same keys in the same order
    write_view(tmp_path, data, np.ones((64, 128)))
    assert json.loads(record_path(tmp_path, "p0").read_text()) == data
    assert list(json.loads(record_path(tmp_path, "p0").read_text())["elements"][0]) == list(data["elements"][0])
    # a typed field cannot hide in extra
    with pytest.raises(TypeError, match="typed fields"):
        replace(rec.elements[0], extra={"distance": 1.0})


# ---------------------------------------------------------------------------------------------- validation

_BOWTIE = [[0.0, 0.0], [2.0, 2.0], [2.0, 0.0], [0.0, 2.0]]
#: (a change to a good record, a text the one error line must hold: the field and the rule)
BAD = [
    (lambda r: r.pop("layout"), "missing key 'layout'"),
    (lambda r: r.update(pano_id="../p0"), "pano_id: invalid panorama id"),
    (lambda r: r.update(method=3), "'method' must be a string"),
    (lambda r: r.update(camera_height=-1.0), "camera_height must be above 0 m"),
    (lambda r: r.update(camera_height="1.5"), "camera_height must be a finite number"),
    (lambda r: r.update(floor_z=1e9), "floor_z: coordinates beyond"),
    (lambda r: r.update(ceiling_z=r["floor_z"]), "ceiling_z = "),
    (lambda r: r["T_world_cam"][0].__setitem__(0, 2.0), "T_world_cam"),
    (lambda r: r.update(T_world_cam=[[1.0]]), "'T_world_cam' must be a finite 4 x 4 matrix"),
    (lambda r: r.update(image_size=[64, 64]), "'image_size' must be [H, 2H]"),
    (lambda r: r.update(floor_polygon=_BOWTIE), "'floor_polygon': the polygon self-intersects"),
    (lambda r: r.update(layout={"corners": []}), "'layout' must be a HorizonNet JSON object"),
    (lambda r: r.update(source_ids=["p1", 3]), "'source_ids' must be a list of panorama ids"),
    (lambda r: r.update(method_info=[]), "'method_info' must be a JSON object"),
    (lambda r: r.update(fusion="yes"), "'fusion' must be a JSON object"),
    (lambda r: r.update(layout_sanitized=[1]), "'layout_sanitized' must be a JSON object"),
    (lambda r: r.update(layout_repaired="star"), "'layout_repaired' must be a JSON object"),
    (lambda r: r.update(polygon_source=1), "'polygon_source' must be a string"),
    (lambda r: r["elements"].pop(), "'elements': "),
    (lambda r: r["elements"][0].update(kind="floor"), "element 0 must be a 'ceiling' element"),
    (lambda r: r["elements"][2].update(frame="camera"), "element 2 is not in the world frame"),
    (lambda r: r["elements"][3].update(normal=[2.0, 0.0, 0.0]), "element 3: 'normal' must be a unit 3-vector"),
    (lambda r: r["elements"][3].update(distance="far"), "element 3: 'distance' must be a finite number"),
    (lambda r: r["elements"][1].update(confidence=1.5), "element 1: 'confidence' must be in [0, 1]"),
    (lambda r: r["elements"][1].update(measured=1), "element 1: 'measured' must be true or false"),
    (lambda r: r.update(status="failed"), "the record of a failed panorama"),
]


@pytest.mark.parametrize(("edit", "want"), BAD, ids=[w for _, w in BAD])
def test_a_bad_record_is_one_value_error_naming_the_file_and_field(base: Path, tmp_path: Path, edit, want) -> None:
    data = _record(base)
    edit(data)
    with pytest.raises(ValueError) as info:
        ViewRecord.from_json(data, "views/p0.json")
    msg = str(info.value)
    assert msg.startswith("views/p0.json: ") and want in msg and "\n" not in msg, msg
    if data.get("status") != "failed":  # (a failed view's record is a good FailedView)
        with pytest.raises(ValueError, match="views/"):  # the writer refuses it too, and writes nothing
            write_view(tmp_path, data, np.ones((64, 128)))
        assert not (tmp_path / "views" / "p0.json").exists()


def test_a_bad_record_in_a_folder_names_its_file(pred: Path) -> None:
    path = record_path(pred, "p1")
    data = json.loads(path.read_text())
    data["elements"][2]["normal"] = [0.0, 0.0, 0.5]
    write_json(path, data)
    with pytest.raises(ValueError, match=r"views/p1\.json: element 2: 'normal' must be a unit 3-vector"):
        read_reconstruction(pred)
    data = json.loads(record_path(pred, "p0").read_text())
    write_json(path, data)  # p0's record under p1's name
    with pytest.raises(ValueError, match=r"p1\.json: pano_id: holds panorama 'p0', not 'p1'"):
        read_reconstruction(pred)


def test_a_summary_with_a_bad_field_is_refused(base: Path) -> None:
    data = json.loads((base / "pred" / "summary.json").read_text())
    for bad in (False, 0, {}):  # null or a list, nothing else
        with pytest.raises(ValueError, match="summary.json: 'floor_consensus' must be a list of JSON objects"):
            ReconstructionSummary.from_json({**data, "floor_consensus": bad}, "summary.json")
    assert ReconstructionSummary.from_json({**data, "floor_consensus": None}, "s").floor_consensus is None
    data["warnings"] = "none"
    with pytest.raises(ValueError, match="summary.json: 'warnings' must be a list of strings"):
        ReconstructionSummary.from_json(data, "summary.json")
    del data["scene_identity"]
    with pytest.raises(ValueError, match="summary.json: no 'scene_identity'"):
        ReconstructionSummary.from_json(data, "summary.json")


# ---------------------------------------------------------------------------------------------- failed views


def _fail(pred: Path, pid: str, error: str) -> None:
    """Make ``pid`` a failed panorama of the folder, as ``reconstruct`` writes one."""
    summary = json.loads((pred / "summary.json").read_text())
    summary["panoramas"] = [p for p in summary["panoramas"] if p["id"] != pid]
    summary["failed"] = [{"id": pid, "error": error}]
    write_json(pred / "summary.json", summary)
    (pred / "views" / f"{pid}.layout_depth.png").unlink()
    write_view(pred, FailedView(pid, error))


def test_a_failed_view_is_read_and_written_as_a_failed_view(pred: Path, tmp_path: Path) -> None:
    _fail(pred, "p2", "panorama 'p2': boom")
    assert json.loads(record_path(pred, "p2").read_text()) == {
        "pano_id": "p2",
        "status": "failed",
        "error": "panorama 'p2': boom",
    }
    fv = read_view(pred, "p2")
    assert isinstance(fv, FailedView) and (fv.pano_id, fv.error) == ("p2", "panorama 'p2': boom")
    recon = read_reconstruction(pred)
    assert recon.ids == ["p0", "p1"] and [(f.pano_id, f.error) for f in recon.failed] == [("p2", "panorama 'p2': boom")]
    # the same from a dict through the writer, and never with a layout range
    assert isinstance(write_view(tmp_path, {"pano_id": "p2", "status": "failed", "error": "x"}), FailedView)
    with pytest.raises(TypeError, match="no layout range"):
        write_view(tmp_path, FailedView("p2", "x"), np.ones((64, 128)))
    # a fused folder holds no record of a failed panorama: its FailedView comes from the summary
    fuse_reconstruction(pred, tmp_path / "fused")
    fused = read_reconstruction(tmp_path / "fused")
    assert not record_path(tmp_path / "fused", "p2").exists()
    assert [(f.pano_id, f.error) for f in fused.failed] == [("p2", "panorama 'p2': boom")]


def test_a_failed_record_where_a_view_is_listed_is_refused(pred: Path) -> None:
    write_view(pred, FailedView("p1", "boom"))
    with pytest.raises(ValueError, match=r"p1\.json: status: the record of a failed panorama"):
        read_reconstruction(pred)
    with pytest.raises(ValueError, match=r"x\.json: 'error' must be a string"):
        FailedView.from_json({"pano_id": "p1", "status": "failed", "error": 3}, "x.json")
    with pytest.raises(ValueError, match=r"x\.json: 'status' must be 'failed'"):
        FailedView.from_json({"pano_id": "p1", "error": "boom"}, "x.json")


# ---------------------------------------------------------------------------------------------- fusion


def test_fusion_of_typed_records_and_of_dicts_is_the_same(base: Path) -> None:
    views = read_reconstruction(base / "pred").views
    for mode in ("elements", "room"):
        typed = fuse_records(views, tol=0.15, mode=mode)
        dicts = fuse_records([v.to_json() for v in views], tol=0.15, mode=mode)
        assert all(isinstance(r, ViewRecord) for r in typed.records)
        assert [_dumps(r.to_json()) for r in typed.records] == [_dumps(r.to_json()) for r in dicts.records]
        assert typed.scene == dicts.scene
        for rec in typed.records:
            assert rec.method == "mono+fusion" and rec.fusion is not None and rec.fusion["mode"] == mode
            assert ("room_render" in rec.fusion) == (mode == "room")
    # the fused folder written by fuse is what fuse_records gives, through the one writer
    fused = fuse_records(views, tol=0.15)
    for rec in fused.records:
        assert _dumps(rec.to_json()) == record_path(base / "fused", rec.pano_id).read_text()
