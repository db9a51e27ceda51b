"""``lm.reconstruct`` on a scene from ``lm.read_scene``: an edited one (in memory or on disk) is refused, naming the
field, never reconstructed from the folder as if unedited; an unedited one (images loaded or not) runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import layoutmvs as lm
from layoutmvs.api import SceneEditedError
from layoutmvs.errors import InputError
from layoutmvs.formats.folder import load_panorama, write_scene


@pytest.fixture()
def tiny_scene(scene_dir: Path) -> Path:
    """The tiny scene folder of tests/conftest.py (read-only: a test that changes it copies it)."""
    return scene_dir


def _refused(scene, tmp_path: Path) -> str:
    out = tmp_path / "rec"
    with pytest.raises(SceneEditedError) as info:
        lm.reconstruct(scene, method="mono", out=out)
    assert isinstance(info.value, InputError) and isinstance(info.value, ValueError)
    assert "\n" not in str(info.value) and not out.exists()
    return str(info.value)


def _pose(scene) -> None:
    scene.panoramas[1].T_world_cam[0, 3] += 0.5


def _removed(scene) -> None:
    del scene.panoramas[2]


def _units(scene) -> None:
    scene.units = "camera-heights"


def _room(scene) -> None:
    scene.rooms[0].ceiling_z += 0.25


def _polygon(scene) -> None:
    scene.rooms[0].floor_polygon = scene.rooms[0].floor_polygon * 1.1


def _image(scene) -> None:
    load_panorama(scene.panoramas[0])
    scene.panoramas[0].image = 255 - scene.panoramas[0].image


def _room_of(scene) -> None:
    scene.panoramas[0].room = None


@pytest.mark.parametrize(
    ("edit", "named"),
    [
        (_pose, "panoramas[1].T_world_cam"),
        (_removed, "panoramas: 3 at read_scene, 2 now"),
        (_units, "units"),
        (_room, "rooms[0].ceiling_z"),
        (_polygon, "rooms[0].floor_polygon"),
        (_image, "panoramas[0].image"),
        (_room_of, "panoramas[0].room"),
    ],
)
def test_an_edited_scene_is_refused_naming_the_field(tiny_scene: Path, tmp_path: Path, edit, named: str) -> None:
    scene = lm.read_scene(tiny_scene)
    edit(scene)
    line = _refused(scene, tmp_path)
    assert f"({named}" in line and "edited in memory" in line and "write_scene" in line


def test_a_folder_changed_on_disk_is_refused(tiny_scene: Path, tmp_path: Path) -> None:
    import shutil

    folder = tmp_path / "scene"
    shutil.copytree(tiny_scene, folder)
    scene = lm.read_scene(folder)
    (folder / "scene.json").write_text((folder / "scene.json").read_text() + "\n")
    assert "changed on disk" in _refused(scene, tmp_path)


def test_an_unedited_scene_runs_and_loading_its_images_is_no_edit(tiny_scene: Path, tmp_path: Path) -> None:
    scene = lm.read_scene(tiny_scene)
    for p in scene.panoramas:
        load_panorama(p)  # the folder's own pixels: not an edit
    scene.panoramas[0].T_world_cam = np.array(scene.panoramas[0].T_world_cam)  # the same pose, a new array
    rec = lm.reconstruct(scene, method="mono", out=tmp_path / "a")
    assert [v.pano_id for v in rec.views] == [p.id for p in scene.panoramas]
    loaded = lm.read_scene(tiny_scene, load_images=True)
    assert len(lm.reconstruct(loaded, method="mono").views) == 3


def test_an_edited_scene_written_out_runs_as_edited(tiny_scene: Path, tmp_path: Path) -> None:
    scene = lm.read_scene(tiny_scene)
    _removed(scene)
    rec = lm.reconstruct(write_scene(scene, tmp_path / "edited"), method="mono")
    assert [v.pano_id for v in rec.views] == [p.id for p in scene.panoramas]
    with pytest.raises(SceneEditedError):
        lm.reconstruct(scene, method="mono")
