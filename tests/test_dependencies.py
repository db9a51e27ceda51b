"""Every third-party package the code imports is declared in pyproject.toml (issue 21: omegaconf and
PyYAML were imported but not declared).

The imports are read with ``ast`` (absolute imports, their top-level name), the standard library is
``sys.stdlib_module_names``, and an import name is mapped to its distribution with
``importlib.metadata.packages_distributions`` (``PIL`` -> Pillow, ``skimage`` -> scikit-image, ...).
A module-level import of ``layoutmvs/`` must be a core dependency; an import inside a function may be
an extra's; the tests' imports may also be the ``dev`` extra's.
"""

from __future__ import annotations

import ast
import importlib.metadata as md
import re
import sys
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
# Import names no installed distribution maps to in this environment (a namespace of another package).
_NAMESPACES = {"mpl_toolkits": "matplotlib"}


def _dist_name(requirement: str) -> str:
    return re.split(r"[<>=!~\[; ]", requirement, maxsplit=1)[0].strip().lower().replace("_", "-")


def _declared(groups: list[str]) -> set[str]:
    project = PYPROJECT["project"]
    names = {_dist_name(r) for r in project["dependencies"]}
    for group in groups:
        names |= {_dist_name(r) for r in project["optional-dependencies"][group]}
    return names


def _imports(root: Path) -> dict[str, set[tuple[str, bool]]]:
    """``{top-level import name: {(file, module_level)}}`` of the absolute imports under ``root``."""
    out: dict[str, set[tuple[str, bool]]] = {}
    for path in sorted(root.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        top_level = {id(node) for node in tree.body}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                where = (path.relative_to(root).as_posix(), id(node) in top_level)
                out.setdefault(name.split(".")[0], set()).add(where)
    return out


def _third_party(imports: dict[str, set[tuple[str, bool]]], own: set[str]) -> dict[str, set[tuple[str, bool]]]:
    return {k: v for k, v in imports.items() if k not in sys.stdlib_module_names and k not in own}


def _distribution(name: str) -> str:
    if name in _NAMESPACES:
        return _NAMESPACES[name]
    dists = md.packages_distributions().get(name)
    assert dists, f"import {name!r}: no installed distribution provides it"
    return dists[0].lower().replace("_", "-")


def test_the_packages_imports_are_declared() -> None:
    core = _declared([])
    extras = _declared(list(PYPROJECT["project"]["optional-dependencies"]))
    missing = []
    for name, uses in sorted(_third_party(_imports(REPO / "layoutmvs"), {"layoutmvs"}).items()):
        dist = _distribution(name)
        module_level = sorted(f for f, top in uses if top)
        if module_level and dist not in core:
            missing.append(f"{name} ({dist}) imported at module level in {module_level[0]} is not a dependency")
        elif dist not in extras:
            missing.append(f"{name} ({dist}) imported in {sorted(uses)[0][0]} is in no dependency or extra")
    assert not missing, "\n".join(missing)


def test_the_tests_imports_are_declared() -> None:
    declared = _declared(["dev"])
    local = {p.stem for p in (REPO / "tests").rglob("*.py")} | {"layoutmvs", "tests"}
    missing = []
    for name, uses in sorted(_third_party(_imports(REPO / "tests"), local).items()):
        dist = _distribution(name)
        if dist not in declared:
            missing.append(f"{name} ({dist}) imported in {sorted(uses)[0][0]} is not a dependency or dev extra")
    assert not missing, "\n".join(missing)


def test_the_logger_configs_have_their_extra() -> None:
    # conf/logger/tensorboard.yaml needs tensorboard: it must be installable from an extra
    assert (REPO / "conf" / "logger" / "tensorboard.yaml").is_file()
    assert "tensorboard" in _declared(["tensorboard"])
    assert {"jupyterlab", "nbclient"} <= _declared(["notebooks"])


def test_the_checker_sees_an_undeclared_import(tmp_path: Path) -> None:
    # the checker itself: a module-level import of a package that is only an extra's is reported
    (tmp_path / "m.py").write_text("import yaml\n\ndef f():\n    import tqdm\n", encoding="utf-8")
    found = _imports(tmp_path)
    assert found["yaml"] == {("m.py", True)}
    assert found["tqdm"] == {("m.py", False)}
    assert _distribution("yaml") == "pyyaml" and _distribution("PIL") == "pillow"
