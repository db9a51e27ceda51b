"""The package layers of docs/design.md: imports run one way, and no private name crosses a module."""

from __future__ import annotations

import ast
import subprocess
import sys
import tomllib
from pathlib import Path

import layoutmvs

ROOT = Path(layoutmvs.__file__).resolve().parent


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


def _contracts() -> list[dict]:
    with open(ROOT.parent / "pyproject.toml", "rb") as f:
        return tomllib.load(f)["tool"]["importlinter"]["contracts"]


def test_imports_run_one_way():
    """import-linter's contracts of pyproject.toml (layers, independence, forbidden), function-level imports
    included."""
    exe = Path(sys.executable).with_name("lint-imports")
    cmd = (
        [str(exe)]
        if exe.is_file()
        else [sys.executable, "-c", "from importlinter.cli import lint_imports_command as c; c()"]
    )
    res = subprocess.run([*cmd, "--no-cache"], cwd=ROOT.parent, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]
    assert f"Contracts: {len(_contracts())} kept, 0 broken." in res.stdout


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


def test_the_layer_contract_names_every_package():
    """Every package and top-level module of layoutmvs is in a layer (a new one must be placed)."""
    layers = next(c for c in _contracts() if c["type"] == "layers")["layers"]
    named = {m.strip().removeprefix("layoutmvs.") for layer in layers for m in layer.replace(":", "|").split("|")}
    here = {p.name for p in ROOT.iterdir() if p.is_dir() and (p / "__init__.py").is_file()}
    here |= {p.stem for p in ROOT.glob("*.py") if p.stem != "__init__"}
    assert here <= named, here - named
    # docs/design.md's layer table names the same packages
    table = (ROOT.parent / "docs" / "design.md").read_text(encoding="utf-8").split("## Package layers", 1)[1]
    assert all(f"`{name}`" in table for name in sorted(here)), [n for n in sorted(here) if f"`{n}`" not in table]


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


def _lazy_imports_without_a_reason() -> list[str]:
    """Function-level imports of the package's own modules (in a function's body) whose run of imports has no
    comment saying why it is not at the top (``# lazy: ...`` above it, or on its line)."""
    bad = []
    for path in sorted(ROOT.rglob("*.py")):
        src = path.read_text(encoding="utf-8")
        lines = src.splitlines()
        for fn in ast.walk(ast.parse(src)):
            if not isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            prev = False
            for st in fn.body:
                own = (
                    isinstance(st, ast.ImportFrom) and (st.level > 0 or (st.module or "").startswith("layoutmvs"))
                ) or (isinstance(st, ast.Import) and any(a.name.startswith("layoutmvs") for a in st.names))
                if own and not prev:
                    above = lines[st.lineno - 2].strip() if st.lineno >= 2 else ""
                    if not above.startswith("#") and "#" not in lines[st.lineno - 1]:
                        bad.append(f"{path.relative_to(ROOT.parent)}:{st.lineno}")
                prev = isinstance(st, ast.Import | ast.ImportFrom)
    return bad


def test_every_lazy_import_says_why():
    """An import of our own code inside a function saves import time or breaks a cycle, and says which; the
    rest stand at the top of the module."""
    bad = _lazy_imports_without_a_reason()
    assert not bad, "\n".join(bad)
