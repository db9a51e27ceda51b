"""The typed multi-view batch (layoutmvs.data.mvs_batch): construction, shape checks, devices, collate, round trip."""

from __future__ import annotations

import inspect
import math
import re

import pytest
import torch
from test_multiview import make_scene

from layoutmvs.data.datamodule import MultiViewDataModule, SplitConfig
from layoutmvs.data.multiview import MultiViewDataset
from layoutmvs.data.mvs_batch import MVSBatch, MVSElements, collate_mvs
from layoutmvs.layout.elements import batch_elements

B, V, H, W = 2, 3, 16, 32


def _elements(b: int = B, e: int = 5, h: int = H // 4) -> MVSElements:
    return MVSElements(
        normals=torch.zeros(b, e, 3),
        index=torch.full((b, h, 2 * h), -1),
        unit_distances=torch.ones(b, e),
        valid=torch.ones(b, e, dtype=torch.bool),
    )


def test_an_inference_batch_needs_images_and_poses_only() -> None:
    batch = MVSBatch(images=torch.rand(B, V, 3, H, W), T_src_ref=torch.eye(4).repeat(B, V - 1, 1, 1))
    assert (batch.batch_size, batch.num_views, batch.num_sources, batch.height, batch.width) == (B, V, V - 1, H, W)
    assert batch.reference_images.shape == (B, 3, H, W) and batch.source_images.shape == (B, V - 1, 3, H, W)
    assert batch.reference_layouts() == [None, None] and batch.elements is None
    labels = torch.zeros(B, 4, 8).long()
    with_el = MVSBatch(batch.images, batch.T_src_ref, elements=_elements(), reference_labels=labels)
    assert with_el.elements.num_elements == 5 and with_el.elements.height == 4
    with pytest.raises(ValueError, match=r"MVSBatch\.depth: depth_loss='pixel' needs it"):
        batch.require("depth", "depth_loss='pixel'")


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("T_src_ref", torch.eye(4).repeat(B, V, 1, 1), "T_src_ref: expected shape (B=2, K=2, 4, 4), got (2, 3, 4, 4)"),
        ("semantic", torch.zeros(B, V, H, H).long(), "semantic: expected shape (B=2, V=3, H=16, W=32), got (2, 3, 16, 16)"),  # noqa: E501
        ("camera_height", torch.ones(B + 1, V), "camera_height: expected shape (B=2, V=3), got (3, 3)"),
        ("reference_labels", torch.zeros(B, H, W).long(), "reference_labels: expected shape (B=2, H/4=4, W/4=8), got (2, 16, 32)"),  # noqa: E501
        ("elements", _elements(h=H // 2), "elements.index: expected shape (B=2, H/4=4, W/4=8), got (2, 8, 16)"),
        ("layout_corners", torch.zeros(B, V, 4, 2), "layout_corners: expected shape (B=2, V=3, N, 3), got (2, 3, 4, 2)"),  # noqa: E501
    ],
    ids=["T_src_ref", "semantic", "camera_height", "reference_labels", "elements", "layout_corners"],
)  # fmt: skip
def test_a_wrong_shape_names_the_field_and_both_shapes(field: str, value: object, message: str) -> None:
    good = {"images": torch.rand(B, V, 3, H, W), "T_src_ref": torch.eye(4).repeat(B, V - 1, 1, 1)}
    with pytest.raises(ValueError, match=re.escape(f"MVSBatch.{message}")) as info:
        MVSBatch(**{**good, field: value})
    assert "\n" not in str(info.value)  # one line


def test_wrong_kinds_and_inconsistent_fields() -> None:
    good = {"images": torch.rand(B, V, 3, H, W), "T_src_ref": torch.eye(4).repeat(B, V - 1, 1, 1)}
    with pytest.raises(TypeError, match=r"MVSBatch\.images: expected a torch.Tensor, got ndarray"):
        MVSBatch(**{**good, "images": good["images"].numpy()})
    with pytest.raises(TypeError, match=r"MVSBatch\.semantic: expected a integer tensor, got torch.float32"):
        MVSBatch(**good, semantic=torch.zeros(B, V, H, W))
    with pytest.raises(ValueError, match=r"MVSBatch\.images: expected shape \(B, V, 3, H, W\), got \(2, 16, 32\)"):
        MVSBatch(**{**good, "images": torch.rand(B, H, W)})
    with pytest.raises(ValueError, match=r"MVSBatch\.pano_ids"):
        MVSBatch(**good, pano_ids=[["a", "b"], ["c", "d"]])
    with pytest.raises(ValueError, match=r"MVSBatch\.layout_num_corners: needed with layout_corners"):
        MVSBatch(**good, layout_corners=torch.zeros(B, V, 4, 3))
    with pytest.raises(ValueError, match=r"MVSElements\.valid: expected shape \(B=2, E=5\), got \(2, 4\)"):
        MVSElements(torch.zeros(B, 5, 3), torch.zeros(B, 4, 8).long(), torch.ones(B, 5), torch.ones(B, 4).bool())
    with pytest.raises(TypeError, match=r"MVSBatch\.elements: expected MVSElements, got dict"):
        MVSBatch(**good, elements={"normals": torch.zeros(B, 5, 3)})  # type: ignore[arg-type]


def _samples(n: int = 3) -> list[dict]:
    ds = MultiViewDataset([make_scene()], num_sources=2, height=H)
    return [ds[i] for i in range(n)]


def test_collate_of_b_samples_stacks_renames_and_pads() -> None:
    samples = _samples()
    samples[1] = {k: v for k, v in samples[1].items() if not k.startswith("layout_c")}  # no layouts
    samples[1].pop("layout_num_corners"), samples[1].pop("layout_occluded")
    batch = collate_mvs(samples)
    assert isinstance(batch, MVSBatch) and batch.batch_size == 3 and batch.num_sources == 2
    torch.testing.assert_close(batch.images[2], samples[2]["image"])
    torch.testing.assert_close(batch.T_src_ref[0], samples[0]["T_src_ref"])
    assert batch.scene_names == ["s0"] * 3 and batch.pano_ids[0] == samples[0]["pano_ids"]
    assert batch.layout_corners.shape == (3, V, 4, 3) and batch.layout_num_corners[1].tolist() == [0, 0, 0]
    assert torch.isnan(batch.layout_corners[1]).all() and not batch.layout_occluded[1].any()
    assert batch.has_semantic.dtype == torch.bool and batch.semantic.dtype == torch.int64
    layouts = batch.reference_layouts()
    assert layouts[0] is not None and layouts[1] is None and layouts[0].width == W
    # no dict form: attributes only
    with pytest.raises(TypeError):
        batch["image"]  # noqa: B018
    assert not hasattr(batch, "get") and not hasattr(batch, "to_dict")
    with pytest.raises(ValueError, match="empty batch"):
        collate_mvs([])
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['extra'\]"):
        collate_mvs([{**samples[0], "extra": 1}])
    with pytest.raises(ValueError, match=r"samples \[1\] lack the key 'depth'"):
        collate_mvs([samples[0], {k: v for k, v in samples[2].items() if k != "depth"}])


def test_to_device_moves_every_tensor_and_keeps_the_rest() -> None:
    batch = collate_mvs(_samples(2))
    batch = MVSBatch(**{**vars(batch), "elements": _elements(), "reference_labels": torch.zeros(B, 4, 8).long()})
    moved = batch.to("meta")
    assert moved is not batch and moved.images.device.type == "meta" and moved.elements.index.device.type == "meta"
    assert moved.layout_occluded.device.type == "meta" and moved.pano_ids == batch.pano_ids
    assert batch.images.device.type == "cpu"  # the original stays
    from lightning_fabric.utilities.apply_func import move_data_to_device

    assert move_data_to_device(batch, torch.device("meta")).T_src_ref.device.type == "meta"  # what Lightning calls


def test_round_trip_through_the_data_module() -> None:
    dm = MultiViewDataModule(scenes=[make_scene(f"s{i}", seed=i) for i in range(3)], num_sources=2, height=H,
                             batch_size=2, split=SplitConfig((0.0, 0.0, 1.0)))  # fmt: skip
    batch = next(iter(dm.test_dataloader()))  # in order, not augmented
    assert isinstance(batch, MVSBatch) and batch.images.shape == (2, V, 3, H, W)
    ds = dm.datasets["test"]
    first = ds[(0, 0)]
    torch.testing.assert_close(batch.images[0], first["image"])
    torch.testing.assert_close(batch.camera_height[0], first["camera_height"])
    el = MVSElements.from_dict(batch_elements(batch.reference_layouts(), H // 4, batch.camera_height[:, 0]))
    assert el.distances is not None and MVSBatch(**{**vars(batch), "elements": el}).elements is el


def test_data_systems_and_methods_share_the_class() -> None:
    from layoutmvs.data import datamodule
    from layoutmvs.methods import mvs_common
    from layoutmvs.systems import mvlayout

    assert datamodule.collate_mvs is collate_mvs
    assert mvlayout.MVSBatch is MVSBatch and mvlayout.MVSElements is MVSElements
    assert mvs_common.MVSBatch is MVSBatch
    assert inspect.signature(mvlayout.MVLayoutSystem.predict_step).parameters["batch"].annotation == "MVSBatch"
    assert inspect.signature(mvs_common.inference_batch).return_annotation.startswith("tuple[MVSBatch")


def test_the_inference_batch_of_a_view() -> None:
    import numpy as np

    from layoutmvs.geometry import relative_pose
    from layoutmvs.methods.base import ViewInput
    from layoutmvs.methods.mvs_common import inference_batch

    panos = make_scene(H=64).panoramas[:3]
    T = torch.from_numpy(np.stack([p.T_world_cam for p in panos]))
    imgs = torch.stack([torch.from_numpy(p.image).permute(2, 0, 1).float() / 255 for p in panos])
    view = ViewInput(
        pano_id="p0",
        image=imgs[0],
        sources=imgs[1:],
        T_src_ref=relative_pose(T[None, 1:], T[None, 0])[0],
        T_world_cam=T[0],
        layout=panos[0].layout,
        semantic=torch.from_numpy(panos[0].semantic).long(),
    )
    batch, el = inference_batch(view, 32)
    assert batch.images.shape == (1, 3, 3, 32, 64) and batch.T_src_ref.dtype == torch.float32
    assert batch.elements.height == 8 and torch.equal(batch.elements.normals, el["normals"])
    assert batch.reference_labels.shape == (1, 8, 16) and batch.semantic is None
    assert not math.isnan(float(batch.elements.unit_distances[0, 0]))
