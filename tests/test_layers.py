"""The package layers of docs/design.md: imports run one way, and no private name crosses a module."""

from __future__ import annotations

import ast
from pathlib import Path

import layoutmvs

ROOT = Path(layoutmvs.__file__).resolve().parent

#: docs/design.md, "Package layers and allowed imports".
LAYERS = {
    "errors": 0,  # the error policy: the standard library only
    "text": 0,  # escaping file-derived text, lengths in the scene's units: the standard library only
    "geometry": 0,
    "layout": 1,
    "io": 1,  # files in and out: JSON, images, PNG range maps, output folders
    "formats": 2,  # the project's file formats and the rules their readers apply
    "eval.metrics": 2,
    "importers": 3,  # other tools' data into scene folders
    "synthetic": 3,  # the renderer of synthetic scenes
    "data": 3,  # what training reads
    "models": 4,
    "systems": 5,
    "checkpoints": 5,
    "methods": 6,
    "fusion": 7,
    "eval": 7,
    "pipeline": 8,
    "report": 8,
    "bench": 9,
    "api": 9,  # the Python API (layoutmvs/__init__.py exports it lazily)
    "batch": 9,
    "train": 9,
    "train_utils": 9,  # the training app's configs, errors and checks
    "cli": 10,
}


def _layer(module: str) -> int:
    parts = module.split(".")[1:]  # drop "layoutmvs"
    for n in (2, 1):
        key = ".".join(parts[:n])
        if key in LAYERS:
            return LAYERS[key]
    return -1  # layoutmvs/__init__.py


def _modules() -> dict[str, Path]:
    out = {}
    for path in ROOT.rglob("*.py"):
        rel = path.relative_to(ROOT.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _imports(module: str, path: Path) -> list[tuple[str, list[str], int]]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("layoutmvs"):
                    found.append((a.name, [], node.lineno))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith("layoutmvs"):
                found.append((target, [a.name for a in node.names], node.lineno))
    return found


def test_imports_run_one_way():
    bad = []
    for module, path in _modules().items():
        me = 11 if module == "layoutmvs" else _layer(module)  # the package exports the API (above the CLI)
        for target, _, line in _imports(module, path):
            if _layer(target) > me:
                bad.append(f"{module}:{line} (layer {me}) imports {target} (layer {_layer(target)})")
    assert not bad, "\n".join(bad)


def test_no_private_name_crosses_a_module():
    bad = []
    for module, path in _modules().items():
        for target, names, line in _imports(module, path):
            if target == module:
                continue
            for name in names:
                if name.startswith("_") and not name.startswith("__"):
                    bad.append(f"{module}:{line} imports {target}.{name}")
    assert not bad, "\n".join(bad)


def test_the_layer_table_knows_every_package():
    packages = {p.name for p in ROOT.iterdir() if p.is_dir() and (p / "__init__.py").is_file()}
    assert packages <= set(LAYERS), packages - set(LAYERS)


def test_nothing_refers_outside_the_repository():
    repo = ROOT.parent
    hits = []
    for path in [*ROOT.rglob("*.py"), repo / "README.md", *(repo / "docs").glob("*.md")]:
        text = path.read_text(encoding="utf-8")
        if "../shared/DESIGN.md" in text or "DESIGN.md" in text:
            hits.append(str(path.relative_to(repo)))
    assert not hits, hits


def test_no_module_is_over_600_lines():
    long = {str(p.relative_to(ROOT)): n for p in ROOT.rglob("*.py") if (n := len(p.read_text().splitlines())) > 600}
    assert not long, long


def test_the_report_sits_below_the_pipeline():
    """``pipeline`` (the demo) imports ``report``, so ``report`` (same layer) never imports ``pipeline``."""
    bad = [
        f"{module}:{line} imports {target}"
        for module, path in _modules().items()
        if module.startswith("layoutmvs.report")
        for target, _, line in _imports(module, path)
        if target.startswith(("layoutmvs.pipeline", "layoutmvs.bench", "layoutmvs.cli", "layoutmvs.train"))
    ]
    assert not bad, "\n".join(bad)


def test_the_package_exports_the_api_lazily():
    """``layoutmvs/__init__.py`` imports only ``layoutmvs.api``, and only inside a function, so that
    ``import layoutmvs`` (which every lower layer may do for ``__file__``) loads nothing else."""
    path = ROOT / "__init__.py"
    tree = ast.parse(path.read_text(encoding="utf-8"))
    top = [n for n in tree.body if isinstance(n, ast.Import | ast.ImportFrom)]
    assert all((n.module if isinstance(n, ast.ImportFrom) else "") in ("__future__", "typing") for n in top)
    targets = {t for t, _, _ in _imports("layoutmvs", path)}
    assert targets <= {"layoutmvs", "layoutmvs.api"}, targets
