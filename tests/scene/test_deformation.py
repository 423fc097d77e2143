"""Deformation on a scene object: keyframed vertices, the packed geometry, and bad input."""

import pytest
import torch

from torchflow.camera import Intrinsics
from torchflow.errors import UserError
from torchflow.scene import Scene, SceneObject
from torchflow.scene.deformation import VertexAnimation
from torchflow.scene.primitives import box
from torchflow.scene.scene import CameraRig
from torchflow.scene.trajectory import Static

CAM = Intrinsics(fx=50.0, fy=50.0, cx=32.0, cy=24.0, width=64, height=48)


def animated_box():
    mesh = box((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    rest = mesh.verts
    keys = torch.stack((rest, rest * 2.0, rest + torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)))
    return mesh, VertexAnimation([0.0, 1.0, 3.0], keys), keys


def test_keys_are_linear_between_and_held_outside():
    mesh, animation, keys = animated_box()
    assert torch.equal(animation.verts(-5.0, mesh.verts), keys[0])
    assert torch.equal(animation.verts(7.0, mesh.verts), keys[2])
    assert torch.equal(animation.verts(1.0, mesh.verts), keys[1])
    torch.testing.assert_close(animation.verts(0.25, mesh.verts), 0.75 * keys[0] + 0.25 * keys[1])
    torch.testing.assert_close(animation.verts(2.5, mesh.verts), 0.25 * keys[1] + 0.75 * keys[2])


def test_scene_places_deformed_vertices_and_keeps_faces():
    mesh, animation, keys = animated_box()
    obj = SceneObject("box", mesh, 1, Static((5.0, 0.0, 0.0)), deformation=animation)
    rig = CameraRig(CAM, Static())
    scene = Scene((obj,), rig, num_frames=4, fps=1.0)
    assert scene.moving_objects and scene.deforming
    verts, faces, _ = scene.world_triangles(0.5)
    offset = torch.tensor([5.0, 0.0, 0.0], dtype=torch.float64)
    torch.testing.assert_close(verts, 0.5 * keys[0] + 0.5 * keys[1] + offset)
    assert torch.equal(faces, scene.world_triangles(2)[1])
    assert bool(scene.geometry.face_nonrigid.all())
    assert int(scene.geometry.face_solid.max()) == -1  # a deforming surface bounds no solid


def test_rigid_scene_is_untouched():
    mesh = box((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    scene = Scene((SceneObject("box", mesh, 1),), CameraRig(CAM, Static()), num_frames=2)
    assert scene.object_verts(1) is scene.geometry.verts
    assert scene.geometry.face_nonrigid is None
    assert not scene.moving_objects


@pytest.mark.parametrize(
    "times, keys, match",
    [
        ([0.0, 0.0], torch.zeros(2, 8, 3), "strictly increasing"),
        ([0.0, float("nan")], torch.zeros(2, 8, 3), "finite"),
        ([0.0, 1.0], torch.zeros(3, 8, 3), r"\(K, V, 3\)"),
        ([0.0, 1.0], torch.full((2, 8, 3), float("inf")), "NaN or Inf"),
    ],
)
def test_bad_animations_are_refused(times, keys, match):
    with pytest.raises(UserError, match=match):
        VertexAnimation(times, keys)


def test_vertex_count_must_match_the_mesh():
    animation = VertexAnimation([0.0], torch.zeros(1, 5, 3))
    with pytest.raises(UserError, match="'box': deformation: the vertex animation has 5 vertices"):
        SceneObject("box", box((0.0, 0.0, 0.0), (1.0, 1.0, 1.0)), 1, deformation=animation)
