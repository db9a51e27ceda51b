"""The command-line parser loads no torch (issue 31): ``layoutmvs --help``, ``layoutmvs <cmd> --help`` and an
argparse error read the methods' names, descriptions and options without importing a method.

Each check runs in a fresh interpreter (this test process has torch loaded already)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

_MAIN = """
import sys
from layoutmvs.cli.main import main
try:
    code = main(sys.argv[1:])
except SystemExit as e:
    code = e.code
sys.stdout.flush()
print("EXIT", code, "TORCH", "torch" in sys.modules, file=sys.stderr)
"""


def _python(code: str, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run(
        [sys.executable, "-c", code, *args], cwd=REPO, env=env, capture_output=True, text=True, timeout=120
    )


def test_building_the_parser_imports_no_torch() -> None:
    code = "import sys, layoutmvs.cli.main as m; m.build_parser(); assert 'torch' not in sys.modules, 'torch'"
    res = _python(code)
    assert res.returncode == 0, res.stderr[-2000:]


@pytest.mark.parametrize(
    ("args", "exit_code", "says"),
    [
        (["--help"], 0, "usage: layoutmvs"),
        (["reconstruct", "--help"], 0, "methods:\n  learned: MVLayoutNet"),
        (["bench", "photometric", "--help"], 0, "usage: layoutmvs bench photometric"),
        (["reconstruct", "scene", "--out", "out", "--method", "nosuch"], 2, "invalid choice: 'nosuch'"),
        (["reconstruct", "scene", "--out", "out", "--bogus"], 2, "unrecognized arguments: --bogus"),
    ],
)
def test_help_and_argument_errors_import_no_torch(args: list[str], exit_code: int, says: str) -> None:
    res = _python(_MAIN, *args)
    assert res.stderr.strip().splitlines()[-1] == f"EXIT {exit_code} TORCH False", res.stderr[-2000:]
    assert says in res.stdout + res.stderr


def test_the_options_are_the_methods_own() -> None:
    """One definition: each method module's options class is the light one the registry lists."""
    from layoutmvs.methods import learned, mono, mono_sp, mvsnet_pf, options, photometric
    from layoutmvs.methods.registry import method_spec
    from layoutmvs.models import photometric as photometric_model
    from layoutmvs.models.photometric_config import PhotometricConfig

    pairs = {
        "mono": mono.MonoOptions,
        "mono-sp": mono_sp.MonoSPOptions,
        "photometric": photometric.PhotometricOptions,
        "learned": learned.LearnedOptions,
        "mvsnet-pf": mvsnet_pf.MVSNetPFOptions,
    }
    for name, cls in pairs.items():
        assert method_spec(name).options is cls and cls.__module__ == options.__name__, name
    assert photometric_model.PhotometricConfig is PhotometricConfig
    assert issubclass(options.PhotometricOptions, PhotometricConfig)
