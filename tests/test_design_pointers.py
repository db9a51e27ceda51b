"""Module docstrings point into docs/design.md instead of repeating it (issue 31): every pointer
``docs/design.md, "<title>"`` in a module docstring names a section of docs/design.md."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import layoutmvs

ROOT = Path(layoutmvs.__file__).resolve().parent
DESIGN = ROOT.parent / "docs" / "design.md"
#: ``docs/design.md, "Title"``, ``docs/design.md's "Title"``, ``(docs/design.md "Title")``
POINTER = re.compile(r"""docs/design\.md(?:'s)?,?\s+"([^"]+)\"""")


def _plain(title: str) -> str:
    """A title as written in Markdown or reStructuredText: backticks and line breaks do not count."""
    return " ".join(title.replace("`", "").split())


def _headings(text: str) -> list[str]:
    return [_plain(line.lstrip("#")) for line in text.splitlines() if re.match(r"#{1,6} ", line)]


def names_a_heading(title: str, headings: list[str]) -> bool:
    """The whole title of a heading, or its leading words when they name one heading only ("Storey plan" for
    "Storey plan (`fused/plan.json`)")."""
    t = _plain(title)
    if t in headings:
        return True
    return len([h for h in headings if h.startswith(t) and h[len(t)] in " ("]) == 1


def _pointers() -> list[tuple[str, str]]:
    found = []
    for path in sorted(ROOT.rglob("*.py")):
        doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
        found += [(str(path.relative_to(ROOT.parent)), m.group(1)) for m in POINTER.finditer(doc)]
    return found


def test_every_pointer_names_a_section_of_design_md() -> None:
    headings = _headings(DESIGN.read_text(encoding="utf-8"))
    pointers = _pointers()
    assert len(pointers) >= 20  # the pattern still finds the docstrings' pointers
    bad = [f"{path}: {title!r}" for path, title in pointers if not names_a_heading(title, headings)]
    assert not bad, "\n".join(bad)


def test_the_rule_refuses_what_is_no_heading() -> None:
    text = "# Top\n## Storey plan (`fused/plan.json`)\n## Planes and layout elements\n## Plan B\n## Plan C\n"
    headings = _headings(text)
    assert names_a_heading("Storey plan (``fused/plan.json``)", headings)
    assert names_a_heading("Storey\nplan", headings) and names_a_heading("Planes", headings)
    assert not names_a_heading("Storey plans", headings) and not names_a_heading("Plan", headings)
    assert not names_a_heading("The room solve", headings)
