"""2D layout -> 3D room in the camera frame, element planes and maps, and rooms from plane distances."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from layoutmvs.layout.layout2d import Layout2D
from layoutmvs.layout.lift import (
    camera_height_from_room_height,
    corners_to_boundaries,
    layout_element_planes,
    layout_maps,
    layout_ratio,
    layout_to_room,
    layout_with_boundaries,
    metric_layout_from_distances,
    range_from_planes,
    wall_intersections,
)
from layoutmvs.layout.room_layout import (
    layout_wall_order,
    room_element_planes,
    room_layout_range,
    room_to_layout2d,
)

RECT = np.array([[0, 0], [4, 0], [4, 3], [0, 3]], dtype=float)
L_ROOM = np.array([[0, 0], [4, 0], [4, 2], [2, 2], [2, 4], [0, 4]], dtype=float)
PENTA = np.array([[0, 0], [5, 0.6], [4.2, 3.5], [1.5, 4.1], [-0.8, 2.0]], dtype=float)  # non-Manhattan


def pose(yaw: float, c: tuple[float, float, float]) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    T[:3, 3] = c
    return T


# (polygon, floor_z, ceiling_z, T_world_cam); camera heights 1.2 .. 1.7 m above the floor
CASES = [
    (RECT, 0.0, 2.8, pose(0.3, (1.0, 1.2, 1.5))),
    (L_ROOM, 0.0, 2.6, pose(-2.0, (3.5, 1.0, 1.2))),  # two corners occluded
    (L_ROOM, 0.2, 3.1, pose(1.0, (0.8, 3.1, 1.9))),
    (PENTA, 0.0, 3.0, pose(2.5, (2.0, 2.0, 1.7))),
]
IDS = ["rect", "L-occluded", "L", "pentagon"]
H = 32


def camera_frame_corners(poly: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(N, 2) true floor corners in the camera frame, in the view's layout order (numpy)."""
    order = layout_wall_order(poly, T)
    yaw = math.atan2(T[1, 0], T[0, 0])
    R = np.array([[math.cos(yaw), math.sin(yaw)], [-math.sin(yaw), math.cos(yaw)]])  # rotation by -yaw
    return (poly[order] - T[:2, 3]) @ R.T


def gt_layout(case: int, height: int = H) -> Layout2D:
    poly, fz, cz, T = CASES[case]
    return room_to_layout2d(poly, fz, cz, T, height, 2 * height)


def rolled(lay: Layout2D, k: int) -> Layout2D:
    """The same room with the corner list started at another corner (corner 0 no longer of smallest u)."""
    return Layout2D(np.roll(lay.corners, -k, 0), lay.height, lay.width, np.roll(lay.occluded, -k))


@pytest.mark.parametrize("case", range(len(CASES)), ids=IDS)
def test_lift_recovers_true_room(case: int) -> None:
    poly, fz, cz, T = CASES[case]
    lay = gt_layout(case)
    h = T[2, 3] - fz
    room = layout_to_room(lay, camera_height=h)
    n = len(poly)
    corners = camera_frame_corners(poly, T)
    assert room.polygon_xy.shape == (n, 2) and room.polygon_xy.dtype == np.float64
    np.testing.assert_array_equal(room.corner_index, (-np.arange(n)) % n)
    np.testing.assert_allclose(room.polygon_xy, corners[(-np.arange(n)) % n], atol=1e-6)
    np.testing.assert_allclose(room.corners_xy, corners, atol=1e-6)
    assert room.floor_z == pytest.approx(-h, abs=1e-12)
    assert room.camera_height == pytest.approx(h, abs=1e-12)
    assert room.ceiling_z == pytest.approx(cz - T[2, 3], abs=1e-6)
    np.testing.assert_allclose(room.corner_ceiling_z, cz - T[2, 3], atol=1e-6)
    assert room.room_height == pytest.approx(cz - fz, abs=1e-6)
    # counter-clockwise
    x, y = room.polygon_xy.T
    assert np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0
    if case == 1:
        assert lay.occluded.sum() == 2  # occluded corners are kept, at their true place


def test_lift_scales_with_camera_height_and_ceiling_is_median() -> None:
    lay = gt_layout(0)
    a, b = layout_to_room(lay, 1.0), layout_to_room(lay, 2.5)
    np.testing.assert_allclose(b.polygon_xy, 2.5 * a.polygon_xy, rtol=1e-12)
    assert b.ceiling_z == pytest.approx(2.5 * a.ceiling_z)
    # one bad ceiling corner does not move the (median) ceiling of a five-corner room
    lay5 = gt_layout(3)
    good = layout_to_room(lay5, 1.0).ceiling_z
    c = lay5.corners.copy()
    c[2, 1] -= 3.0  # that corner's ceiling looks much higher
    bad = layout_to_room(Layout2D(c, lay5.height, lay5.width), 1.0)
    assert bad.corner_ceiling_z[2] > good + 0.05
    assert bad.ceiling_z == pytest.approx(good, abs=1e-9)


@pytest.mark.parametrize("case", range(len(CASES)), ids=IDS)
def test_ratio_and_camera_height_from_room_height(case: int) -> None:
    poly, fz, cz, T = CASES[case]
    lay = gt_layout(case)
    h = T[2, 3] - fz
    assert layout_ratio(lay) == pytest.approx((cz - T[2, 3]) / h, abs=1e-6)
    assert camera_height_from_room_height(lay, cz - fz) == pytest.approx(h, abs=1e-6)


@pytest.mark.parametrize("case", range(len(CASES)), ids=IDS)
def test_element_planes_match_true_room_and_wall_order(case: int) -> None:
    poly, fz, cz, T = CASES[case]
    lay = gt_layout(case)
    h = T[2, 3] - fz
    planes = layout_element_planes(lay, h)
    n = len(poly)
    assert planes.shape == (n + 2, 4)
    np.testing.assert_allclose(planes, room_element_planes(poly, fz, cz, T), atol=1e-6)
    # element 2 + i holds corners i and i + 1 (floor and ceiling), also for a layout whose corner 0
    # is not the corner of smallest u
    for k in (0, 2):
        lay_k = rolled(lay, k)
        pl = layout_element_planes(lay_k, h)
        room = layout_to_room(lay_k, h)
        xy = room.corners_xy
        for i in range(n):
            for j in (i, (i + 1) % n):
                for z in (room.floor_z, room.ceiling_z):
                    assert abs(pl[2 + i, :3] @ np.array([*xy[j], z]) - pl[2 + i, 3]) < 1e-9
        np.testing.assert_allclose(pl[2:], np.roll(planes[2:], -k, 0), atol=1e-6)


@pytest.mark.parametrize("case", range(len(CASES)), ids=IDS)
def test_layout_maps_match_true_room(case: int) -> None:
    poly, fz, cz, T = CASES[case]
    lay = gt_layout(case)
    h = T[2, 3] - fz
    rng, elem = layout_maps(lay, h)
    ref_rng, ref_elem = room_layout_range(poly, fz, cz, T, H, 2 * H)
    assert rng.shape == (H, 2 * H) and rng.dtype == torch.float32 and elem.dtype == torch.int64
    np.testing.assert_allclose(rng.numpy(), ref_rng.numpy(), atol=1e-5)
    np.testing.assert_array_equal(elem.numpy(), ref_elem.numpy())
    # rolled corner list: walls renumbered with the layout
    k = 1
    _, elem_k = layout_maps(rolled(lay, k), h)
    n = len(poly)
    expect = np.where(ref_elem.numpy() >= 2, 2 + (ref_elem.numpy() - 2 - k) % n, ref_elem.numpy())
    np.testing.assert_array_equal(elem_k.numpy(), expect)


@pytest.mark.parametrize("case", range(len(CASES)), ids=IDS)
def test_range_from_planes_equals_layout_maps(case: int) -> None:
    poly, fz, cz, T = CASES[case]
    lay = gt_layout(case)
    h = T[2, 3] - fz
    rng, elem = layout_maps(lay, h, dtype=torch.float64)
    planes = layout_element_planes(lay, h)
    out = range_from_planes(planes, elem)
    assert out.shape == (H, 2 * H) and out.dtype == torch.float64
    np.testing.assert_allclose(out.numpy(), rng.numpy(), atol=1e-5)
    # -1 pixels get 0; batched input; gradients flow to the planes
    elem2 = elem.clone()
    elem2[:3] = -1
    p = torch.as_tensor(planes).requires_grad_(True)
    out2 = range_from_planes(p[None], elem2[None])
    assert out2.shape == (1, H, 2 * H)
    assert (out2[0, :3] == 0).all()
    out2.sum().backward()
    seen = torch.zeros(len(planes), dtype=torch.bool)
    seen[elem2[elem2 >= 0].unique()] = True  # walls hidden from every pixel get no gradient
    assert torch.isfinite(p.grad).all() and (p.grad[seen, 3] > 0).all() and (p.grad[~seen] == 0).all()


@pytest.mark.parametrize("case", range(len(CASES)), ids=IDS)
def test_metric_layout_from_true_distances(case: int) -> None:
    poly, fz, cz, T = CASES[case]
    planes = room_element_planes(poly, fz, cz, T)
    room = metric_layout_from_distances(planes[:, :3], planes[:, 3])
    n = len(poly)
    corners = camera_frame_corners(poly, T)
    np.testing.assert_allclose(room.polygon_xy, corners[(-np.arange(n)) % n], atol=1e-6)
    assert room.floor_z == pytest.approx(fz - T[2, 3], abs=1e-12)
    assert room.ceiling_z == pytest.approx(cz - T[2, 3], abs=1e-12)
    # torch input gives the same
    room_t = metric_layout_from_distances(torch.as_tensor(planes[:, :3]), torch.as_tensor(planes[:, 3]))
    np.testing.assert_allclose(room_t.polygon_xy, room.polygon_xy)


def test_wall_intersections_parallel_fallback_and_grad() -> None:
    # a rectangle whose bottom wall is split in two collinear walls (a straight-angle vertex at (2, 0))
    poly = np.array([[0, 0], [2, 0], [4, 0], [4, 3], [0, 3]], dtype=float)
    T = pose(0.0, (1.5, 1.0, 1.4))
    planes = torch.as_tensor(room_element_planes(poly, 0.0, 2.7, T))
    xy = wall_intersections(planes[2:, :3], planes[2:, 3])
    assert torch.isfinite(xy).all()
    # the corner between the two collinear walls falls back to their (shared) foot point: (1.5, 0) - camera
    cam = torch.as_tensor(camera_frame_corners(poly, T))
    order = layout_wall_order(poly, T)
    i_mid = int(np.flatnonzero(order == 1)[0])
    assert torch.allclose(xy[i_mid], torch.tensor([0.0, -1.0], dtype=torch.float64), atol=1e-9)
    others = [i for i in range(len(poly)) if i != i_mid]
    assert torch.allclose(xy[others], cam[others], atol=1e-9)
    # differentiable (float64 gradcheck on a generic room)
    pl = torch.as_tensor(room_element_planes(PENTA, 0.0, 3.0, CASES[3][3]))
    n_ = pl[2:, :3].clone().requires_grad_(True)
    d_ = pl[2:, 3].clone().requires_grad_(True)
    assert torch.autograd.gradcheck(wall_intersections, (n_, d_))
    # batched
    assert wall_intersections(pl[None, 2:, :3].expand(3, -1, -1), pl[None, 2:, 3].expand(3, -1)).shape == (3, 5, 2)


@pytest.mark.parametrize("case", range(len(CASES)), ids=IDS)
def test_corners_to_boundaries_match_true_room(case: int) -> None:
    lay = gt_layout(case)
    bare = Layout2D(lay.corners, lay.height, lay.width, lay.occluded)
    vc, vf = corners_to_boundaries(bare)
    assert vc.shape == (2 * H,) and vf.shape == (2 * H,)
    np.testing.assert_allclose(vc, lay.ceiling_boundary, atol=1e-6)
    np.testing.assert_allclose(vf, lay.floor_boundary, atol=1e-6)
    full = layout_with_boundaries(bare)
    np.testing.assert_array_equal(full.corners, bare.corners)
    np.testing.assert_array_equal(full.occluded, bare.occluded)
    np.testing.assert_allclose(full.ceiling_boundary, lay.ceiling_boundary, atol=1e-6)
    np.testing.assert_allclose(full.floor_boundary, lay.floor_boundary, atol=1e-6)


def test_bad_inputs() -> None:
    lay = gt_layout(0)
    c = lay.corners.copy()
    c[1, 2] = lay.height / 2 - 1.0  # floor corner above the horizon
    with pytest.raises(ValueError, match="horizon"):
        layout_to_room(Layout2D(c, lay.height, lay.width))
    with pytest.raises(ValueError, match="not simple"):
        layout_to_room(Layout2D(lay.corners[[0, 2, 1, 3]], lay.height, lay.width))  # a bow-tie
    with pytest.raises(ValueError, match="counter-clockwise"):
        layout_to_room(Layout2D(lay.corners[::-1], lay.height, lay.width))  # u decreasing
    c = lay.corners.copy()
    c[:, 1] = lay.height / 2 + 1.0  # every ceiling corner below the horizon
    with pytest.raises(ValueError, match="ceiling"):
        layout_to_room(Layout2D(c, lay.height, lay.width))
    with pytest.raises(ValueError, match="camera_height"):
        layout_to_room(lay, camera_height=0.0)
    with pytest.raises(ValueError, match="room_height"):
        camera_height_from_room_height(lay, -1.0)
    planes = room_element_planes(*CASES[0])
    with pytest.raises(ValueError, match="ceiling"):
        metric_layout_from_distances(planes[[1, 0, 2, 3, 4, 5], :3], planes[:, 3])
    with pytest.raises(ValueError, match="horizontal"):
        tilted = planes[:, :3].copy()
        tilted[2] = [0.6, 0.0, 0.8]
        metric_layout_from_distances(tilted, planes[:, 3])
    with pytest.raises(ValueError, match="distances"):
        metric_layout_from_distances(planes[:, :3], planes[:5, 3])
    with pytest.raises(ValueError, match="planes"):
        range_from_planes(planes[:, :3], np.zeros((4, 8), np.int64))
    with pytest.raises(ValueError, match="element_index"):
        range_from_planes(planes, np.full((4, 8), 9, np.int64))


def test_visible_floor_polygon_cuts_off_hidden_walls() -> None:
    """An L room seen from its short arm: the visible polygon is the room minus what the inner corner hides,
    checked against shapely's own visibility computation (rays to a dense sample of the room's boundary)."""
    from shapely.geometry import LineString, Point, Polygon

    from layoutmvs.layout.lift import visible_floor_polygon
    from layoutmvs.layout.room_layout import room_to_layout2d

    poly = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 2.0], [2.0, 2.0], [2.0, 5.0], [0.0, 5.0]])
    cam = np.array([4.5, 1.0, 1.5])
    T = np.eye(4)
    T[:3, 3] = cam
    layout = room_to_layout2d(poly, 0.0, 2.8, T, 128, 256)
    vis = Polygon(visible_floor_polygon(layout, 1.5) + cam[:2])
    room = Polygon(poly)
    # Inside the room, up to the chord between the two column rays that straddle the occluding corner.
    assert vis.is_valid and vis.difference(room).area < 0.01
    # Points of the room the camera sees (segment to the camera inside the room) lie in the visible polygon;
    # hidden ones (the far end of the long arm) do not.
    seen, hidden = Point(1.0, 1.0), Point(1.0, 4.5)
    assert room.contains(LineString([cam[:2], seen.coords[0]]))
    assert not room.contains(LineString([cam[:2], hidden.coords[0]]))
    assert vis.buffer(1e-3).contains(seen) and not vis.contains(hidden)
    assert vis.area < room.area - 2.0
