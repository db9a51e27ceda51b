"""pyproject.toml lists the packages by hand (a package-dir mapping is invisible to packages.find): keep
the list in step with the folders of layoutmvs/ and conf/ (shipped as layoutmvs.conf)."""

from __future__ import annotations

import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _folders(root: Path, prefix: str, suffixes: tuple[str, ...]) -> set[str]:
    out = set()
    for folder in [root, *root.rglob("*")]:
        if (
            folder.is_dir()
            and "__pycache__" not in folder.parts
            and any(f.suffix in suffixes for f in folder.iterdir() if f.is_file())
        ):
            rel = folder.relative_to(root).parts
            out.add(".".join((prefix, *rel)))
    return out


def test_every_package_folder_is_listed() -> None:
    setuptools = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert setuptools["package-dir"] == {"layoutmvs": "layoutmvs", "layoutmvs.conf": "conf"}
    expected = _folders(REPO / "layoutmvs", "layoutmvs", (".py", ".safetensors")) | _folders(
        REPO / "conf", "layoutmvs.conf", (".py", ".yaml")
    )
    assert set(setuptools["packages"]) == expected
    assert (REPO / "conf" / "__init__.py").is_file()  # Hydra's pkg:// source needs it
    assert setuptools["package-data"]["layoutmvs.conf"] == ["*.yaml", "**/*.yaml"]
