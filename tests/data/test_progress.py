"""layoutmvs.io.progress: plain lines (no carriage returns) off a terminal, tqdm's bar on one."""

from __future__ import annotations

import io

import pytest

from layoutmvs.io.progress import Progress


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_plain_lines_at_each_tenth_and_the_end():
    out = io.StringIO()
    with Progress(20, "generate", "scene", stream=out) as bar:
        for _ in range(20):
            bar.update()
    text = out.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    counts = [int(line.split(": ")[1].split("/")[0]) for line in lines]
    assert counts == [2, 4, 6, 8, 10, 12, 14, 16, 18, 20]  # nine tenths on the way, then the end once
    assert all(line.startswith("generate: ") and "/20 scene(s), " in line for line in lines)


def test_few_steps_one_line_each_and_close_is_idempotent():
    out = io.StringIO()
    bar = Progress(3, "reconstruct (photometric)", "pano", stream=out)
    for _ in range(3):
        bar.update()
    bar.close()
    bar.close()
    assert [line.split(" pano")[0] for line in out.getvalue().splitlines()] == [
        "reconstruct (photometric): 1/3",
        "reconstruct (photometric): 2/3",
        "reconstruct (photometric): 3/3",
    ]


def test_disabled_writes_nothing():
    out = io.StringIO()
    with Progress(5, "x", "step", enabled=False, stream=out) as bar:
        for _ in range(5):
            bar.update()
    assert out.getvalue() == ""


def test_terminal_gets_tqdm_bar():
    out = _Tty()
    with Progress(4, "generate", "scene", stream=out) as bar:
        for _ in range(4):
            bar.update()
    assert "\r" in out.getvalue() and "4/4" in out.getvalue()


def test_negative_total_refused():
    with pytest.raises(ValueError, match="total"):
        Progress(-1, "x", "step")


def test_generate_writes_plain_lines_off_a_terminal(tmp_path, capfd):
    from layoutmvs.synthetic.generate import GeneratorConfig, generate_scenes

    cfg = GeneratorConfig(preset="mixed", height=32, views_min=2, views_max=2)
    generate_scenes(tmp_path / "scenes", scenes=1, seed=3, config=cfg, progress=True)
    err = capfd.readouterr().err
    assert "\r" not in err and "generate: 1/1 scene(s)" in err
