"""``device`` and ``dtype`` parametrisation of the geometry tests (options ``--device`` / ``--dtype``).

The options are registered in ``tests/conftest.py``. Every test here that takes a ``device`` or a
``dtype`` argument runs once per requested value; a device that is not available is skipped with its
reason. A test that pins its own ``dtype`` with ``@pytest.mark.parametrize`` keeps it. Outside this
folder the root ``dtype`` fixture (float32, float64) is unchanged.
"""

from __future__ import annotations

import pytest
import torch

_DTYPES = {
    "float16": torch.float16,
    "half": torch.float16,
    "bfloat16": torch.bfloat16,
    "float32": torch.float32,
    "float": torch.float32,
    "float64": torch.float64,
    "double": torch.float64,
}


def _split(value: str) -> list[str]:
    return [v.strip() for v in value.split(",") if v.strip()]


def _available(device: str) -> str | None:
    """None if ``device`` can be used, else the reason it cannot."""
    try:
        dev = torch.device(device)
    except RuntimeError as err:
        return f"bad device {device!r}: {err}"
    if dev.type == "cpu":
        return None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            return "CUDA is not available"
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            return f"{device}: only {torch.cuda.device_count()} CUDA device(s)"
        return None
    if dev.type == "mps":
        return None if torch.backends.mps.is_available() else "MPS is not available"
    return None if getattr(torch, dev.type, None) is not None else f"unknown device type {dev.type!r}"


def requested_devices(config: pytest.Config) -> list[str]:
    names = _split(config.getoption("--device"))
    if names == ["all"]:
        names = ["cpu"] + [d for d in ("cuda", "mps") if _available(d) is None]
    return names


def requested_dtypes(config: pytest.Config) -> list[torch.dtype]:
    names = _split(config.getoption("--dtype"))
    if names == ["all"]:
        names = ["float16", "bfloat16", "float32", "float64"]
    unknown = [n for n in names if n not in _DTYPES]
    if unknown:
        raise pytest.UsageError(f"--dtype: unknown dtype(s) {unknown}; choose from {sorted(_DTYPES)} or 'all'")
    return list(dict.fromkeys(_DTYPES[n] for n in names))


def _pinned(metafunc: pytest.Metafunc, name: str) -> bool:
    """Whether the test parametrises ``name`` itself."""
    for mark in metafunc.definition.iter_markers("parametrize"):
        argnames = mark.args[0]
        names = [a.strip() for a in argnames.split(",")] if isinstance(argnames, str) else list(argnames)
        if name in names:
            return True
    return False


@pytest.hookimpl(tryfirst=True)  # before the root `dtype` fixture's own params are applied: ours replace them
def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "device" in metafunc.fixturenames and not _pinned(metafunc, "device"):
        params = []
        for name in requested_devices(metafunc.config):
            reason = _available(name)
            marks = [pytest.mark.skip(reason=reason)] if reason else []
            params.append(pytest.param(name if reason else torch.device(name), id=name, marks=marks))
        metafunc.parametrize("device", params)
    if "dtype" in metafunc.fixturenames and not _pinned(metafunc, "dtype"):
        dtypes = requested_dtypes(metafunc.config)
        metafunc.parametrize("dtype", dtypes, ids=[str(d).removeprefix("torch.") for d in dtypes])
