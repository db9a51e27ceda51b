"""layoutmvs.text: the one place file-derived text is escaped (terminal, HTML) and lengths get their unit."""

from __future__ import annotations

import io

import pytest

from layoutmvs.text import TerminalStream, area, html_text, length, terminal

#: Hostile strings a scene, a record or a name may hold: OSC title, CSI clear, BEL, NUL, C1 (CSI, OSC), DEL,
#: bidi override / isolate, line separator, a lone surrogate, markup and quotes.
HOSTILE = [
    "\x1b]0;owned\x07",
    "\x1b[2J\x1b[H",
    "bell\x07",
    "nul\x00byte",
    "c1\x9b2J\x9d0;t\x9c",
    "del\x7f",
    "abc\u202edcba",
    "iso\u2066late\u2069",
    "line\u2028sep",
    "sur\ud800rogate",
    "cr\roverwrite",
    "new\nline",
]
MARKUP = ["<script>alert(1)</script>", "\"quoted\" & 'single'", "</b><img src=x onerror=alert(1)>"]
UNSAFE = set(map(chr, [*range(0x20), *range(0x7F, 0xA0), 0x202A, 0x202B, 0x202C, 0x202D, 0x202E, 0x2066, 0x2069]))
UNSAFE |= {"\u2028", "\u2029", "\ud800"}


def _clean(s: str) -> bool:
    return not (set(s) & UNSAFE)


@pytest.mark.parametrize("s", HOSTILE)
def test_terminal_shows_every_control_as_a_visible_escape(s: str) -> None:
    out = terminal(s)
    assert _clean(out), repr(out)
    assert "\\x" in out or "\\u" in out  # visible, not dropped: the reader sees something was there
    assert terminal("plain ascii, é, 日本") == "plain ascii, é, 日本"  # ordinary text as it is


@pytest.mark.parametrize("s", HOSTILE + MARKUP)
def test_html_text_escapes_controls_and_markup(s: str) -> None:
    out = html_text(s)
    assert _clean(out) and "<" not in out and ">" not in out and '"' not in out and "'" not in out


def test_the_stream_keeps_newlines_and_tabs_and_escapes_the_rest() -> None:
    buf = io.StringIO()
    stream = TerminalStream(buf)
    print("a\tb", *HOSTILE, sep="|", file=stream)
    text = buf.getvalue()
    assert text.endswith("\n") and "a\tb" in text
    assert _clean(text.replace("\n", "").replace("\t", "")) and "\\x1b]0;owned\\x07" in text and "\\u202e" in text


@pytest.mark.parametrize(
    ("units", "expect", "short"),
    [
        ("m", "1.58 m", "1.58 m"),
        ("camera-heights", "1.58 camera heights", "1.58 ch"),
        ("unknown", "1.58 (unknown units)", "1.58 (unknown units)"),
    ],
)
def test_length_knows_the_units(units: str, expect: str, short: str) -> None:
    assert length(1.578, units) == expect and length(1.578, units, short=True) == short
    assert length(float("nan"), units) == "-" and length(None, units) == "-"
    assert " m" not in length(2.0, units) or units == "m"
    assert ("m\u00b2" in area(3.0, units)) == (units == "m")


def test_a_hostile_unit_is_escaped_in_lengths() -> None:
    assert _clean(length(1.0, "\x1b]0;x\x07")) and "\\x1b" in length(1.0, "\x1b]0;x\x07")
