"""Far from the origin: the whole scene and its trajectories translated by 1e5 m and 1e6 m render, in
float32, the same flow and masks as at the origin (transforms are made camera-relative in float64)."""

from __future__ import annotations

from functools import lru_cache

import pytest
import torch

from tests.extreme.helpers import MEDIUM, camera_pose, ground, scene_of, two_poses
from torchflow.scene import primitives
from torchflow.scene.presets import paper_sequence
from torchflow.scene.scene import SceneObject
from torchflow.scene.trajectory import ConstantVelocity
from torchflow.truth import render_pair

OFFSETS = [(1e5, 0.0, 0.0), (0.0, -1e5, 1e5), (-1e6, 1e6, 0.0), (1e6, 1e6, 1e6)]
OUTPUTS = ("flow", "mask", "valid", "flow_backward", "mask_backward", "depth", "object_id")
FLOW_TOL_PX = 1e-3
MASK_AGREEMENT = 0.999


def compare(reference, far):
    for flow_key, mask_key in (("flow", "mask"), ("flow_backward", "mask_backward")):
        agreement = (reference[mask_key] == far[mask_key]).float().mean()
        assert float(agreement) >= MASK_AGREEMENT, f"{mask_key} agrees on only {float(agreement):.5f}"
        both = (reference[mask_key] == 0) & (far[mask_key] == 0)
        assert both.float().mean() > 0.3
        diff = (reference[flow_key] - far[flow_key]).abs()[:, both]
        assert float(diff.max()) < FLOW_TOL_PX, f"{flow_key} differs by {float(diff.max()):.3g} px"
    surface = torch.isfinite(reference["depth"])
    assert torch.equal(surface, torch.isfinite(far["depth"]))
    rel = ((reference["depth"] - far["depth"]) / reference["depth"]).abs()[surface]
    assert float(rel.max()) < 1e-5
    assert (reference["object_id"] == far["object_id"]).float().mean() >= MASK_AGREEMENT


def paper_scene(name):
    return paper_sequence(name, size=MEDIUM.size)


@lru_cache(maxsize=4)
def at_the_origin(name, frame):
    return render_pair(paper_scene(name), frame, outputs=OUTPUTS)


@pytest.mark.parametrize("name,frame", [("complex-S4T1", 3), ("S2T1", 7)])
@pytest.mark.parametrize("offset", OFFSETS)
def test_paper_sequence_far_from_the_origin(name, frame, offset):
    far = render_pair(paper_scene(name).translated(offset), frame, outputs=OUTPUTS)
    compare(at_the_origin(name, frame), far)


@pytest.mark.parametrize("offset", [(1e5, 1e5, 0.0), (1e6, -1e6, 0.0)])
def test_fast_crossing_object_far_from_the_origin(offset):
    """A car crossing 1 m in front of a turning camera: large flow, occlusion and near-plane masks."""
    car = primitives.box((0.0, 0.0, 0.75), (4.0, 1.8, 1.5))
    objects = [
        SceneObject("ground", ground(), 0),
        SceneObject("wall", primitives.box((30.0, 0.0, 5.0), (1.0, 40.0, 10.0)), 1),
        SceneObject("car", car, 2, ConstantVelocity((4.0, 6.0, 0.0), (0.0, -40.0, 0.0), yaw_deg=90.0)),
    ]
    scene = scene_of(two_poses(camera_pose(), camera_pose((0.6, 0.05, 1.5), yaw=3.0)), objects, MEDIUM)
    compare(render_pair(scene, 0, outputs=OUTPUTS), render_pair(scene.translated(offset), 0, outputs=OUTPUTS))
