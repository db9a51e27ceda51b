"""Finding scene folders (folders with a ``scene.json``) under a root: what the training data and the
training app's config check search, without importing torch (:mod:`layoutmvs.data.multiview` re-exports it)."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["find_scene_folders"]


def find_scene_folders(root: str | Path) -> list[Path]:
    """Scene folders under ``root``, sorted: ``root`` itself if it holds ``scene.json``, else every
    folder below it that does (searched recursively, not below a scene folder)."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"scene root {str(root)!r} is not a folder")
    if (root / "scene.json").is_file():
        return [root]
    found: list[Path] = []
    for dirpath, dirnames, filenames in os.walk(root):
        if "scene.json" in filenames:
            found.append(Path(dirpath))
            dirnames.clear()
        else:
            dirnames.sort()
    return sorted(found)
