"""The pixel <-> angle formulas live in layoutmvs.geometry only (issue 21: they were re-derived in 14 places).

Checked on the syntax tree, not with grep: outside ``layoutmvs/geometry`` no expression may have the
shape of one of the formulas (``pi * (1 - 2 u / W)``, ``pi * (0.5 - v / H)``, ``H * (0.5 - phi / pi)``,
``W / 2 * (1 - theta / pi)``), and the fixed camera height is the named constant, never the literal.
The functions themselves are checked against an independent computation (the bearing of
``pixel_to_bearing``) for floats, numpy arrays and tensors.
"""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from geometry_base import BaseTester

from layoutmvs.geometry import (
    FIXED_CAMERA_HEIGHT,
    column_to_longitude,
    latitude_to_row,
    longitude_to_column,
    pixel_to_bearing,
    row_to_latitude,
)

PACKAGE = Path(__file__).resolve().parents[2] / "layoutmvs"


def _is_pi(node: ast.AST) -> bool:
    return (isinstance(node, ast.Attribute) and node.attr == "pi") or (isinstance(node, ast.Name) and node.id == "pi")


def _is_const(node: ast.AST, values: tuple[float, ...]) -> bool:
    return isinstance(node, ast.Constant) and isinstance(node.value, int | float) and float(node.value) in values


def _formula(node: ast.AST) -> bool:
    """``c - x / y`` (c = 0.5 or 1) next to a ``pi``: the shape of every equirectangular angle formula."""
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Mult):
        for a, b in ((node.left, node.right), (node.right, node.left)):
            if isinstance(b, ast.BinOp) and isinstance(b.op, ast.Sub) and _is_const(b.left, (0.5, 1.0)):
                if isinstance(b.right, ast.BinOp) and isinstance(b.right.op, ast.Div):
                    if _is_pi(a) or _is_pi(b.right.right):  # pi * (c - x / y) or y * (c - x / pi)
                        return True
    return False


def find_formulas(source: str) -> list[int]:
    """Line numbers of the expressions of :func:`_formula`'s shape and of the literal 1.6 in ``source``."""
    tree = ast.parse(source)
    # a module-level UPPER_CASE constant may be 1.6 (a line width, say): it is named, not a stray camera height
    named = {
        id(node.value)
        for node in tree.body
        if isinstance(node, ast.Assign) and all(isinstance(t, ast.Name) and t.id.isupper() for t in node.targets)
    }
    lines = []
    for node in ast.walk(tree):
        if _formula(node):
            lines.append(node.lineno)
        elif _is_const(node, (1.6,)) and id(node) not in named:
            lines.append(node.lineno)
    return sorted(lines)


def test_no_angle_formula_outside_geometry() -> None:
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        if rel.parts[0] == "geometry" or rel.parts[0] == "synthetic" and path.name != "photoreal.py":
            continue  # the synthetic scene generator draws sizes in metres (1.6 m doors are not a camera height)
        found += [f"layoutmvs/{rel.as_posix()}:{line}" for line in find_formulas(path.read_text(encoding="utf-8"))]
    assert not found, "re-derived equirectangular formulas / the literal camera height:\n" + "\n".join(found)


@pytest.mark.parametrize(
    "code",
    [
        "theta = math.pi * (1.0 - 2.0 * u / W)",
        "phi = np.pi * (0.5 - v / H)",
        "v = H * (0.5 - phi / math.pi)",
        "u = 0.5 * W * (1.0 - theta / pi)",
        "u = (1 - theta / math.pi) * 0.5",
        "h = 1.6",
    ],
)
def test_the_checker_finds_each_formula(code: str) -> None:
    assert find_formulas(code) == [1]


def test_the_checker_leaves_other_arithmetic_alone() -> None:
    assert find_formulas("a = 0.5 * (1.0 - x / y)\nb = math.pi * 2.0\nc = (1.0 - t) * math.pi\nd = 1.5") == []
    assert find_formulas("LINE_WIDTH = 1.6\n") == [] and find_formulas("def f(h=1.6):\n    pass\n") == [1]


@pytest.mark.parametrize("kind", ["float", "numpy", "torch64", "torch32"])
def test_the_formulas_match_the_bearing(kind: str) -> None:
    H, W = 64, 128
    rng = np.random.default_rng(0)
    uv = np.stack([rng.uniform(0, W, 50), rng.uniform(0.5, H - 0.5, 50)], 1)
    b = pixel_to_bearing(torch.as_tensor(uv), H, W).numpy()  # independent: the unit rays
    theta_ref, phi_ref = np.arctan2(b[:, 1], b[:, 0]), np.arcsin(b[:, 2])
    if kind == "float":
        theta = np.array([column_to_longitude(float(u), W) for u in uv[:, 0]])
        phi = np.array([row_to_latitude(float(v), H) for v in uv[:, 1]])
        assert isinstance(column_to_longitude(1.0, W), float)
    elif kind == "numpy":
        theta, phi = column_to_longitude(uv[:, 0], W), row_to_latitude(uv[:, 1], H)
        assert isinstance(theta, np.ndarray)
    else:
        dtype = torch.float64 if kind == "torch64" else torch.float32
        t_uv = torch.as_tensor(uv, dtype=dtype)
        t_theta, t_phi = column_to_longitude(t_uv[:, 0], W), row_to_latitude(t_uv[:, 1], H)
        assert t_theta.dtype == dtype and t_phi.dtype == dtype
        theta, phi = t_theta.double().numpy(), t_phi.double().numpy()
    tol = 1e-5 if kind == "torch32" else 1e-10
    np.testing.assert_allclose(np.angle(np.exp(1j * (theta - theta_ref))), 0.0, atol=tol)
    np.testing.assert_allclose(phi, phi_ref, atol=tol)
    # the inverses
    np.testing.assert_allclose(np.mod(longitude_to_column(theta, W), W), uv[:, 0], atol=1e-3 if tol > 1e-9 else 1e-8)
    np.testing.assert_allclose(latitude_to_row(phi, H), uv[:, 1], atol=1e-3 if tol > 1e-9 else 1e-8)


def test_gradients_flow() -> None:
    u = torch.tensor([10.0, 50.0], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: column_to_longitude(x, 128), (u,))
    assert torch.autograd.gradcheck(lambda x: row_to_latitude(x, 64), (u,))
    assert torch.autograd.gradcheck(lambda x: latitude_to_row(x / 100, 64), (u,))
    assert torch.autograd.gradcheck(lambda x: longitude_to_column(x / 100, 128), (u,))


def test_the_fixed_camera_height_is_one_number() -> None:
    from layoutmvs.methods.mono import FIXED_CAMERA_HEIGHT as MONO
    from layoutmvs.systems.layout import LayoutSystem

    assert MONO == FIXED_CAMERA_HEIGHT == 1.6 and math.isfinite(FIXED_CAMERA_HEIGHT)
    import inspect

    assert inspect.signature(LayoutSystem.__init__).parameters["fixed_camera_height"].default == FIXED_CAMERA_HEIGHT


class _AngleTester(BaseTester):
    """The per-op contract for the four elementwise formulas (``ref`` the formula in float64)."""

    size = 0
    ref = staticmethod(lambda x, size: x)

    def test_smoke(self, device, dtype):
        x = torch.tensor([0.25, 1.0, 3.5], device=device, dtype=dtype)
        out = self.op(x, self.size)
        assert out.dtype == dtype and out.device == x.device and out.shape == x.shape
        self.assert_close(out, self.ref(x.double(), self.size).to(dtype))

    @pytest.mark.parametrize("batch_size", [1, 2, 5])
    def test_cardinality(self, batch_size, device, dtype):
        x = torch.rand(batch_size, 3, 4, device=device, dtype=dtype)
        assert self.op(x, self.size).shape == (batch_size, 3, 4)

    def test_exception(self):
        for bad in (0, -4, 2.5, True):
            with pytest.raises(ValueError, match="expected a positive image size"):
                self.op(torch.zeros(2), bad)

    def test_gradcheck(self, device):
        self.gradcheck(lambda x: self.op(x, self.size), (torch.rand(4, device=device),))

    def test_dynamo(self, device, dtype):
        self.check_compiled(lambda x: self.op(x, self.size), torch.rand(2, 3, device=device, dtype=dtype))


class TestColumnToLongitude(_AngleTester):
    op = staticmethod(column_to_longitude)
    size = 128
    ref = staticmethod(lambda u, w: math.pi - 2 * math.pi * u / w)


class TestLongitudeToColumn(_AngleTester):
    op = staticmethod(longitude_to_column)
    size = 128
    ref = staticmethod(lambda t, w: w / 2 - w * t / (2 * math.pi))


class TestRowToLatitude(_AngleTester):
    op = staticmethod(row_to_latitude)
    size = 64
    ref = staticmethod(lambda v, h: math.pi / 2 - math.pi * v / h)


class TestLatitudeToRow(_AngleTester):
    op = staticmethod(latitude_to_row)
    size = 64
    ref = staticmethod(lambda p, h: h / 2 - h * p / math.pi)
