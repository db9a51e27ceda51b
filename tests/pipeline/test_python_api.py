"""The Python API (``import layoutmvs as lm``): the same numbers as the commands, typed results, in-memory scenes,
temporary folders that go with their result, and bad settings named."""

from __future__ import annotations

import gc
import json
from pathlib import Path

import numpy as np
import pytest

import layoutmvs as lm
from layoutmvs.cli.main import main
from layoutmvs.formats.record_types import Reconstruction, ViewRecord
from layoutmvs.formats.scene import Scene

OPTS = {"height": 64}


@pytest.fixture(scope="module")
def cli_outputs(scene_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("cli")
    rec, fused = root / "rec", root / "fused"
    assert main(["reconstruct", str(scene_dir), "--out", str(rec), "-q", "-o", "height=64"]) == 0
    assert main(["fuse", str(rec), "--out", str(fused)]) == 0
    return rec, fused


def _views(folder: Path) -> dict[str, dict]:
    return {p.name: json.loads(p.read_text()) for p in sorted((folder / "views").glob("*.json"))}


def test_reconstruct_gives_the_commands_records(scene_dir: Path, cli_outputs: tuple[Path, Path], tmp_path: Path):
    scene = lm.read_scene(scene_dir)
    assert isinstance(scene, Scene) and len(scene.panoramas) == 3
    rec = lm.reconstruct(scene, method="photometric", options=OPTS, out=tmp_path / "rec")
    assert isinstance(rec, Reconstruction) and all(isinstance(v, ViewRecord) for v in rec.views)
    assert _views(tmp_path / "rec") == _views(cli_outputs[0])  # byte for byte the command's records
    assert [v.pano_id for v in rec.views] == [p.id for p in scene.panoramas]


def test_an_in_memory_scene_and_its_temporary_folder(scene_mem: Scene, scene_dir: Path, cli_outputs) -> None:
    rec = lm.reconstruct(scene_mem, options=OPTS)  # not from a folder: written to a temporary one
    folder = rec.folder
    assert folder.is_dir()
    want = {json.loads(p.read_text())["pano_id"]: p for p in (cli_outputs[0] / "views").glob("*.json")}
    for v in rec.views:
        other = json.loads(want[v.pano_id].read_text())
        assert v.camera_height == pytest.approx(other["camera_height"], abs=1e-9)
        np.testing.assert_allclose(v.floor_polygon, other["floor_polygon"], atol=1e-9)
    del rec
    gc.collect()
    assert not folder.exists()  # the temporary folders go with the result


def test_fuse_and_export_give_the_commands_rooms(cli_outputs: tuple[Path, Path], tmp_path: Path) -> None:
    rec_dir, fused_dir = cli_outputs
    fused = lm.fuse(lm.read_reconstruction(rec_dir))
    want = json.loads((fused_dir / "scene_layout.json").read_text())["rooms"]
    assert json.loads(json.dumps(fused.rooms)) == want
    plan = json.loads((fused_dir / "plan.json").read_text())  # the storey plan, as fuse wrote it
    assert json.loads(json.dumps(fused.plan)) == plan
    out = lm.export(fused, tmp_path / "plan.geojson")  # with a plan, GeoJSON exports the plan's rooms and walls
    data = json.loads(out.read_text())
    assert data["type"] == "FeatureCollection"
    rooms = [f for f in data["features"] if f["properties"].get("kind") == "room"]
    assert len(rooms) == len(plan["rooms"]) == len(want)
    ring = np.asarray(rooms[0]["geometry"]["coordinates"][0], dtype=float)
    np.testing.assert_allclose(ring[:-1], np.asarray(plan["rooms"][0]["polygon"]), atol=1e-6)
    with pytest.raises(FileExistsError, match=r"exists \(pass overwrite=True"):  # in the API's words
        lm.export(fused, out)
    (tmp_path / "mine.geojson").write_text("{}")
    with pytest.raises(FileExistsError, match="not a layoutmvs"):
        lm.export(fused_dir, tmp_path / "mine.geojson", overwrite=True)
    assert (tmp_path / "mine.geojson").read_text() == "{}"


def test_bad_settings_are_named(scene_dir: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown setting.*'heigth'"):
        lm.reconstruct(scene_dir, heigth=3)
    with pytest.raises(ValueError, match="unknown option|heigth"):
        lm.reconstruct(scene_dir, options={"heigth": 64}, out=tmp_path / "r")
    assert not (tmp_path / "r").exists()
    with pytest.raises(FileNotFoundError, match="no such folder"):
        lm.reconstruct(tmp_path / "missing")
    with pytest.raises(ValueError, match="format"):
        lm.export(tmp_path, tmp_path / "plan.xyz")
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        lm.nothing  # noqa: B018


def test_tour_from_python(scene_dir: Path, tmp_path: Path) -> None:
    from layoutmvs.pipeline.config import ReconstructConfig

    data = json.loads((scene_dir / "scene.json").read_text())
    pans = [{"image": p["image"], "id": p["id"], "T_world_cam": p["T_world_cam"]} for p in data["panoramas"]]
    (tmp_path / "poses.json").write_text(json.dumps({"panoramas": pans}))
    summary = lm.tour(
        scene_dir, tmp_path / "poses.json", tmp_path / "t", reconstruct=ReconstructConfig(options=OPTS), report=False
    )
    assert summary.steps["adapt"].status == "skipped" and summary.exit_code == 0
    ran = ["import", "adapt", "reconstruct", "fuse"]
    assert summary.to_json() == {**json.loads((tmp_path / "t" / "tour.json").read_text()), "ran": ran}
    assert (tmp_path / "t" / "fused" / "scene_layout.json").is_file()
