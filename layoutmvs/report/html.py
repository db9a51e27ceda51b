"""The report's HTML: one static page, no script, no network; every image a relative path next to it.

Small builders (:func:`table`, :func:`figure`, :func:`section`) return HTML text with every value
escaped (:func:`esc`: ``html.escape(..., quote=True)``, control characters replaced), text and attribute
alike, whatever it holds (a panorama id, a method or scene name, a file path, an option value);
:func:`page` wraps the sections with the inline stylesheet and a table of contents. :func:`href` makes a
relative link's target safe (percent-encoded, never a scheme such as ``javascript:``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any
from urllib.parse import quote

from layoutmvs.text import html_text

__all__ = ["esc", "href", "fmt", "table", "figure", "section", "note", "page"]


_STYLE = """
body { font-family: "DejaVu Sans", Arial, sans-serif; margin: 0 auto; max-width: 1100px; padding: 1em 1.5em;
       color: #222; background: #fff; line-height: 1.4; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; } h2 { border-bottom: 2px solid #1f4e8c; padding-bottom: 0.1em; }
h3 { margin-bottom: 0.3em; }
table { border-collapse: collapse; margin: 0.5em 0 1em 0; font-size: 0.88em; }
th, td { border: 1px solid #bbb; padding: 0.2em 0.5em; text-align: right; }
th { background: #eef2f7; } td.l, th.l { text-align: left; }
td { overflow-wrap: anywhere; } .scroll { max-width: 100%; overflow-x: auto; }
figure { margin: 0.5em 0 1.2em 0; } figure img { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-size: 0.85em; color: #555; }
.note { background: #fff8e1; border-left: 4px solid #f0b400; padding: 0.3em 0.7em; font-size: 0.9em; }
.meta { color: #555; font-size: 0.9em; } nav a { margin-right: 1em; }
.grid { display: flex; flex-wrap: wrap; gap: 1em; } .grid figure { flex: 1 1 480px; }
"""


def esc(x: Any) -> str:
    """HTML-escaped text of ``x`` (for text and for quoted attribute values): :func:`layoutmvs.text.html_text`
    (control characters and bidi controls shown as visible escapes, ``& < > " '`` escaped)."""
    return html_text(x)


def href(path: str) -> str:
    """A relative link target for an ``href`` / ``src`` attribute: each path segment percent-encoded
    (so no ``:`` can start a scheme and no quote can end the attribute), then HTML-escaped."""
    return esc(quote(str(path), safe="/#"))


def fmt(x: Any, digits: int = 3) -> str:
    """A number with ``digits`` decimals, ``-`` for ``None`` / NaN; other values as text."""
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int | float):
        return "-" if not math.isfinite(float(x)) else f"{float(x):.{digits}f}"
    return str(x)


def table(header: Sequence[str], rows: Sequence[Sequence[Any]], left: int = 1) -> str:
    """A table; the first ``left`` columns are left-aligned (names), the others right-aligned (numbers)."""

    def cell(tag: str, k: int, v: Any) -> str:
        cls = ' class="l"' if k < left else ""
        return f"<{tag}{cls}>{esc(v)}</{tag}>"

    head = "".join(cell("th", k, h) for k, h in enumerate(header))
    body = "\n".join("<tr>" + "".join(cell("td", k, v) for k, v in enumerate(r)) + "</tr>" for r in rows)
    return f'<div class="scroll"><table>\n<tr>{head}</tr>\n{body}\n</table></div>\n'


def figure(src: str, caption: str, alt: str | None = None) -> str:
    """An image (``src`` relative to the page) with its caption."""
    return (
        f'<figure><img src="{href(src)}" alt="{esc(alt or caption)}" loading="eager">'
        f"<figcaption>{esc(caption)}</figcaption></figure>\n"
    )


def note(text: str) -> str:
    return f'<p class="note">{esc(text)}</p>\n'


def section(anchor: str, title: str, body: str, level: int = 2) -> str:
    return f'<section id="{esc(anchor)}">\n<h{level}>{esc(title)}</h{level}>\n{body}</section>\n'


def page(title: str, meta: Sequence[str], toc: Sequence[tuple[str, str]], sections: Sequence[str]) -> str:
    """The whole page: title, meta lines, links to the sections, the sections."""
    nav = " ".join(f'<a href="#{esc(a)}">{esc(t)}</a>' for a, t in toc)
    meta_html = "".join(f'<p class="meta">{esc(m)}</p>\n' for m in meta)
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        '<link rel="icon" href="data:,">\n'
        f"<title>{esc(title)}</title>\n<style>{_STYLE}</style>\n</head>\n<body>\n"
        f"<h1>{esc(title)}</h1>\n{meta_html}<nav>{nav}</nav>\n" + "".join(sections) + "</body>\n</html>\n"
    )
