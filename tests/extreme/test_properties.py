"""Property-based extremes: near-plane-heavy random scenes against the reference, watertightness of random
planar meshes, and flow of random static scenes against the depth-and-pose reprojection."""

from __future__ import annotations

import math

import numpy as np
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.extreme.helpers import SMALL, camera_motion, camera_pose, ground, reprojection, scene_of, two_poses
from tests.raster.helpers import EDGE_TOL_PX, assert_matches_reference, cameras, coverage_per_face
from tests.raster.reference import clip_near, edge_distance, polygon_coverage, project
from torchflow import rasterize
from torchflow.scene import primitives
from torchflow.scene.scene import SceneObject
from torchflow.scene.trajectory import Static
from torchflow.truth import MASK_BEHIND, MASK_LEAVES, render_pair

FEW = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def near_plane_scenes(draw, max_faces: int = 12):
    """Triangles whose vertices mostly lie within ±0.3 of the near plane, many crossing it, some sharing
    vertices; also vertices exactly on it and at the camera centre."""
    cam = draw(cameras())
    near = draw(st.sampled_from([0.05, 0.5]) | st.floats(0.01, 1.0))
    num_faces = draw(st.integers(1, max_faces))
    num_verts = draw(st.integers(3, 3 * num_faces))
    depth = st.floats(near - 0.3, near + 0.3) | st.sampled_from([near, 0.0, -near, near + 2.0])
    unit = st.floats(-1.0, 2.0)
    verts = []
    for _ in range(num_verts):
        z, u, v = draw(depth), draw(unit) * cam.width, draw(unit) * cam.height
        scale = max(abs(z), near)
        verts.append(((u - cam.cx) / cam.fx * scale, (v - cam.cy) / cam.fy * scale, z))
    index = st.integers(0, num_verts - 1)
    faces = draw(st.lists(st.tuples(index, index, index), min_size=num_faces, max_size=num_faces))
    return np.array(verts), np.array(faces, dtype=np.int64).reshape(-1, 3), cam, near, draw(st.booleans())


@FEW
@given(scene=near_plane_scenes(), double=st.booleans())
def test_near_plane_heavy_scenes_match_reference(scene, double):
    verts, faces, cam, near, cull = scene
    dtype = torch.float64 if double else torch.float32
    v = torch.from_numpy(verts).to(dtype)
    f = torch.from_numpy(faces)
    frags = rasterize(v, f, cam, near=near, cull_backfaces=cull)
    assert_matches_reference(frags, 0, v, f, cam, near=near, cull_backfaces=cull)


def rotation(a: float, b: float, c: float) -> torch.Tensor:
    ca, sa, cb, sb, cc, sc = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c), math.sin(c)
    rz = torch.tensor([[ca, -sa, 0.0], [sa, ca, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    ry = torch.tensor([[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]], dtype=torch.float64)
    rx = torch.tensor([[1.0, 0.0, 0.0], [0.0, cc, -sc], [0.0, sc, cc]], dtype=torch.float64)
    return rz @ ry @ rx


@st.composite
def planar_meshes(draw):
    """A jittered n×m grid triangulated at random, in a random plane in front of (or across) the near
    plane. Interior vertices move up to 0.3 of a cell, boundary vertices only along the boundary, so the
    outline stays the parallelogram of the four corners and no triangle folds over."""
    nu, nv = draw(st.integers(1, 5)), draw(st.integers(1, 4))
    jitter = st.floats(-0.3, 0.3)
    points = []
    for i in range(nu + 1):
        for j in range(nv + 1):
            du = draw(jitter) if 0 < i < nu else 0.0
            dv = draw(jitter) if 0 < j < nv else 0.0
            points.append(((i + du) / nu, (j + dv) / nv))
    faces = []
    for i in range(nu):
        for j in range(nv):
            a, b, c, d = (
                i * (nv + 1) + j,
                (i + 1) * (nv + 1) + j,
                (i + 1) * (nv + 1) + j + 1,
                i * (nv + 1) + j + 1,
            )
            faces += [(a, b, c), (a, c, d)] if draw(st.booleans()) else [(a, b, d), (b, c, d)]
    angles = [draw(st.floats(-1.2, 1.2)) for _ in range(3)]
    size = draw(st.floats(0.5, 6.0))
    depth = draw(st.floats(0.3, 8.0))
    centre = torch.tensor(
        [draw(st.floats(-0.5, 0.5)), draw(st.floats(-0.5, 0.5)), depth], dtype=torch.float64
    )
    local = torch.tensor(
        [(size * (p - 0.5), size * (q - 0.5) * 0.8, 0.0) for p, q in points], dtype=torch.float64
    )
    verts = local @ rotation(*angles).T + centre
    order = draw(st.permutations(range(len(faces))))
    faces = torch.tensor([faces[k] for k in order], dtype=torch.int64)
    corners = [0, nu * (nv + 1), nu * (nv + 1) + nv, nv]
    return verts, faces, corners, draw(cameras(max_width=32, max_height=24))


@FEW
@given(mesh=planar_meshes(), double=st.booleans())
def test_random_planar_meshes_are_watertight(mesh, double):
    verts, faces, corners, cam = mesh
    near = 0.05
    v = verts if double else verts.float()
    count = coverage_per_face(v, faces, cam, near=near).sum(0)
    assert int(count.max()) <= 1, f"pixels covered twice at {torch.nonzero(count > 1)[:5].tolist()}"
    combined = rasterize(v, faces, cam, near=near)
    assert torch.equal(combined.covered[0], count == 1)
    outline = clip_near(v.double().numpy()[corners], near)
    if len(outline) < 3:
        assert not bool(combined.covered.any())
        return
    uv = project(outline, cam)
    expected = polygon_coverage(uv, cam.width, cam.height)
    decided = edge_distance(uv, cam.width, cam.height) > EDGE_TOL_PX
    wrong = decided & ((count.numpy() == 1) != expected)
    assert not wrong.any(), f"holes or spill at {np.argwhere(wrong)[:5].tolist()}"


@st.composite
def static_scenes(draw):
    """A ground plane, one to four random boxes, and a random small ego-motion between two frames."""
    objects = [SceneObject("ground", ground(), 0)]
    for k in range(draw(st.integers(1, 4))):
        centre = (draw(st.floats(3.0, 30.0)), draw(st.floats(-8.0, 8.0)), draw(st.floats(0.0, 3.0)))
        size = tuple(draw(st.floats(0.3, 6.0)) for _ in range(3))
        box = primitives.box(centre, size)
        yaw = draw(st.floats(-45.0, 45.0))
        objects.append(SceneObject(f"box{k}", box, k + 1, Static((0.0, 0.0, 0.0), yaw_deg=yaw)))
    height = draw(st.floats(0.8, 2.5))
    start = camera_pose(
        (0.0, 0.0, height), draw(st.floats(-5, 5)), draw(st.floats(-5, 5)), draw(st.floats(-3, 3))
    )
    step = [draw(st.floats(-0.5, 0.5)) for _ in range(3)]
    turn = [draw(st.floats(-2.0, 2.0)) for _ in range(3)]
    end = start @ camera_pose(tuple(step), *turn) @ torch.linalg.inv(camera_pose((0.0, 0.0, 0.0)))
    return scene_of(two_poses(start, end), objects, SMALL)


@FEW
@given(scene=static_scenes())
def test_static_scene_flow_is_the_depth_and_pose_reprojection(scene):
    out = render_pair(scene, 0, outputs=("flow", "mask", "valid", "depth"), dtype=torch.float64)
    expected, z1 = reprojection(out["depth"], camera_motion(scene), scene.intrinsics)
    valid = out["valid"]
    assert bool(torch.isfinite(out["flow"][:, valid]).all())
    if valid.any():
        assert float((out["flow"] - expected).abs()[:, valid].max()) < 1e-3
    # documented codes: valid points land in the image in front of the camera
    u1 = torch.arange(SMALL.width, dtype=torch.float64) + 0.5 + expected[0]
    v1 = (torch.arange(SMALL.height, dtype=torch.float64) + 0.5)[:, None] + expected[1]
    landed = (u1 >= 0) & (u1 < SMALL.width) & (v1 >= 0) & (v1 < SMALL.height) & (z1 >= 0.05)
    assert bool(landed[valid].all())
    surface = torch.isfinite(out["depth"])
    assert bool((out["mask"][surface & (z1 < 0.05 * (1 - 1e-9))] == MASK_BEHIND).all())
    assert not bool(((out["mask"] == MASK_LEAVES) & landed).any())
