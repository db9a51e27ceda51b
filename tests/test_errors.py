"""The one error policy (layoutmvs.errors), used by the CLI and by training (issue 21, item 4)."""

from __future__ import annotations

from pathlib import Path

import pytest

from layoutmvs.cli.main import main
from layoutmvs.errors import (
    DEBUG_ENV,
    EXIT_BUG,
    EXIT_INPUT,
    InputError,
    SceneFormatError,
    debug_enabled,
    is_input_error,
)


@pytest.mark.parametrize("value", ["1", "true", "TRUE", "yes", " on "])
def test_debug_on(value: str) -> None:
    assert debug_enabled({DEBUG_ENV: value}) is True


@pytest.mark.parametrize("value", ["", "0", "false", "False", "no", "off"])
def test_debug_off(value: str) -> None:
    assert debug_enabled({DEBUG_ENV: value}) is False and debug_enabled({}) is False


def test_a_debug_typo_is_refused() -> None:
    with pytest.raises(ValueError, match="LAYOUTMVS_DEBUG='ture': expected one of"):
        debug_enabled({DEBUG_ENV: "ture"})


def test_training_reads_the_same_switch() -> None:
    import layoutmvs.train as train

    assert train.debug_enabled is debug_enabled and train.DEBUG_ENV == DEBUG_ENV


@pytest.mark.parametrize(
    "exc, user",
    [
        (ValueError("x"), True),  # raised here, not inside numpy / torch: see below
        (InputError("x"), True),
        (SceneFormatError("scene.json: units: ..."), True),
        (FileNotFoundError("x"), True),
        (PermissionError("x"), True),
        (FileExistsError("x"), True),
        (UnicodeDecodeError("utf-8", b"\xff", 0, 1, "bad"), True),
        (MemoryError(), True),
        (KeyError("x"), False),
        (AttributeError("x"), False),
        (TypeError("x"), False),
        (IndexError("x"), False),
    ],
)
def test_which_errors_are_input(exc: BaseException, user: bool) -> None:
    assert is_input_error(exc) is user


@pytest.mark.parametrize("exc", [KeyError("elements"), AttributeError("'NoneType' object has no attribute 'x'")])
def test_a_key_or_attribute_error_of_our_code_is_a_bug(exc: BaseException, monkeypatch, tmp_path: Path, capsys) -> None:
    import layoutmvs.pipeline.reconstruct as rc

    def boom(*a, **k):
        raise exc

    monkeypatch.setattr(rc, "reconstruct_scene", boom)
    assert main(["reconstruct", str(tmp_path), "--out", str(tmp_path / "o")]) == EXIT_BUG
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"internal error: {type(exc).__name__}" in err[0] and "--debug" in err[0]


def test_the_cli_refuses_a_debug_typo_in_one_line(monkeypatch, tmp_path: Path, capsys) -> None:
    monkeypatch.setenv(DEBUG_ENV, "maybe")
    assert main(["reconstruct", str(tmp_path), "--out", str(tmp_path / "o")]) == EXIT_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    want = "layoutmvs: error: LAYOUTMVS_DEBUG='maybe': expected one of 1, true, yes, on (on) or 0, false, no, off (off)"
    assert err == [want]
    monkeypatch.setenv(DEBUG_ENV, "false")  # off means off (it turned debugging on in one place before)
    assert main(["reconstruct", str(tmp_path / "none"), "--out", str(tmp_path / "o")]) == EXIT_INPUT
    assert "Traceback" not in capsys.readouterr().err


def _raised(fn) -> BaseException:
    try:
        fn()
    except Exception as exc:
        return exc
    raise AssertionError("no error")


@pytest.mark.parametrize(
    "fn",
    [
        lambda: __import__("numpy").stack([__import__("numpy").zeros(2), __import__("numpy").zeros(3)]),
        lambda: __import__("torch").zeros(3).view(2, 2),  # torch's (a RuntimeError: a bug anyway)
        lambda: __import__("numpy").linalg.cholesky(-__import__("numpy").eye(2)),  # LinAlgError is a ValueError
        lambda: __import__("torch").nn.functional.interpolate(__import__("torch").zeros(1, 1, 2), size=(1, 1)),
    ],
)
def test_a_value_error_inside_numpy_or_torch_is_a_bug(fn) -> None:
    assert is_input_error(_raised(fn)) is False


def test_a_value_error_of_ours_or_a_decoding_error_is_input() -> None:
    import json

    from layoutmvs.geometry.checks import check_shape

    assert is_input_error(_raised(lambda: check_shape(__import__("torch").zeros(2), [3], "x")))
    assert is_input_error(_raised(lambda: json.loads("{")))  # raised in the json module: still the user's file
    assert is_input_error(_raised(lambda: b"\xff".decode("utf-8")))


def test_a_numpy_value_error_is_exit_1_saying_it_is_a_bug(monkeypatch, tmp_path: Path, capsys) -> None:
    import numpy as np

    import layoutmvs.pipeline.reconstruct as rc

    monkeypatch.setattr(rc, "reconstruct_scene", lambda *a, **k: np.stack([np.zeros(2), np.zeros(3)]))
    assert main(["reconstruct", str(tmp_path), "--out", str(tmp_path / "o")]) == EXIT_BUG
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "internal error: ValueError" in err[0] and "please report it" in err[0]
