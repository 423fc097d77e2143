"""Shared pieces of the rasteriser tests: tolerances, random scenes, comparison with the reference.

Tolerances, and why:

- `EDGE_TOL_PX` (1e-6 px) and `DEPTH_GAP_TOL` (1e-6 relative): the reference and `rasterize` both decide
  coverage in float64 but with different arithmetic (polygon crossings from either end, a different clip
  point formula), so a pixel centre within rounding distance of an edge, or two faces at equal depth up to
  rounding, may go either way. Both differ by ~1e-13 in practice, so 1e-6 leaves a wide safety factor while
  still testing every pixel that is not a genuine near-tie. Exact ties are tested separately, on purpose.
- Depth / barycentrics, float64: 1e-9 (relative depth, absolute barycentrics). Observed worst ~5e-13 on
  random scenes: both sides intersect the ray with the face's plane in float64.
- Depth / barycentrics, float32: 1e-4. `rasterize` evaluates the plane coefficients in float64 and the
  per-pixel arithmetic in float32 (observed worst ~2e-5 on random scenes, from grazing planes); the reference
  sees the same float32-rounded vertices, so only that arithmetic is measured. For a plane seen at a
  grazing angle the float32 depth D / (r · N) is only as good as its conditioning κ = |r| |N| / |r · N|
  allows, so the depth tolerance is max(1e-4, 4 · 2^-24 · κ) (a falsifying example with κ ~ 8700 gave
  1.2e-4 relative), and pixels with κ > 1e5 (tolerance above 2.4 %) are left out of the depth check.
"""

from __future__ import annotations

import numpy as np
import torch
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from tests.raster.reference import rasterize_reference
from torchflow import Intrinsics, rasterize

EDGE_TOL_PX = 1e-6
DEPTH_GAP_TOL = 1e-6
TOL = {torch.float32: 1e-4, torch.float64: 1e-9}
EPS = {torch.float32: 2.0**-24, torch.float64: 2.0**-53}

# `device` / `dtype` fixtures are constant across the examples of one test, so reusing them is safe.
SCENE_SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
REFERENCE_SETTINGS = settings(SCENE_SETTINGS, max_examples=150)


@st.composite
def cameras(draw, max_width: int = 24, max_height: int = 20) -> Intrinsics:
    """Small images with random focal lengths and principal points (also off the image)."""
    width = draw(st.integers(4, max_width))
    height = draw(st.integers(4, max_height))
    return Intrinsics(
        fx=draw(st.floats(4.0, 40.0)),
        fy=draw(st.floats(4.0, 40.0)),
        cx=draw(st.floats(-0.25, 1.25)) * width,
        cy=draw(st.floats(-0.25, 1.25)) * height,
        width=width,
        height=height,
    )


@st.composite
def scenes(draw, max_faces: int = 30):
    """(verts (V, 3) float64 array, faces (F, 3) int64 array, cam, near, cull_backfaces).

    Vertices are drawn in front of, on, across and behind the near plane (also at z = 0); most project near
    the image. Faces are either separate triangles or index a shared vertex pool (which also yields
    repeated indices, i.e. zero-area faces, and shared edges).
    """
    cam = draw(cameras())
    near = draw(st.sampled_from([0.05, 0.3, 1.0]) | st.floats(0.01, 2.0))
    num_faces = draw(st.integers(1, max_faces))
    shared = draw(st.booleans())
    num_verts = draw(st.integers(3, 3 * num_faces)) if shared else 3 * num_faces
    depth = st.floats(-1.0, 5.0) | st.sampled_from([near, 0.0, 1.0, 2.0])
    unit = st.floats(-0.3, 1.3)
    verts = []
    for _ in range(num_verts):
        z, u, v = draw(depth), draw(unit) * cam.width, draw(unit) * cam.height
        scale = max(abs(z), 0.1)
        verts.append(((u - cam.cx) / cam.fx * scale, (v - cam.cy) / cam.fy * scale, z))
    if shared:
        index = st.integers(0, num_verts - 1)
        faces = draw(st.lists(st.tuples(index, index, index), min_size=num_faces, max_size=num_faces))
    else:
        faces = np.arange(num_verts).reshape(num_faces, 3)
    return np.array(verts), np.array(faces, dtype=np.int64).reshape(-1, 3), cam, near, draw(st.booleans())


def assert_matches_reference(frags, b, verts, faces, cam, near=0.05, cull_backfaces=False):
    """Check batch element `b` of `frags` against the reference on every pixel that is not a near-tie.

    `verts` must be the exact values rasterised (already rounded to the tested dtype). Depth and
    barycentrics are checked at every covered pixel against the reference hit of the face reported there,
    near-tie or not. Returns the reference, for further checks.
    """
    dtype = frags.depth.dtype
    verts64 = verts.detach().cpu().double().numpy() if isinstance(verts, torch.Tensor) else verts
    faces = faces.cpu().numpy() if isinstance(faces, torch.Tensor) else faces
    ref = rasterize_reference(verts64, faces, cam, near=near, cull_backfaces=cull_backfaces)
    face_id = frags.face_id[b].cpu().numpy()
    depth = frags.depth[b].detach().cpu().double().numpy()
    bary = frags.bary[b].detach().cpu().double().numpy()
    assert not np.isnan(depth).any() and not np.isnan(bary).any()

    decided = (ref.edge_margin >= EDGE_TOL_PX) & (ref.depth_gap >= DEPTH_GAP_TOL)
    wrong = decided & (face_id != ref.face_id)
    assert not wrong.any(), (
        f"face_id differs from the reference at (row, col) {np.argwhere(wrong)[:5].tolist()}: "
        f"got {face_id[wrong][:5].tolist()}, expected {ref.face_id[wrong][:5].tolist()}"
    )

    empty = face_id < 0
    assert np.all(np.isposinf(depth[empty])) and np.all(bary[empty] == 0)
    rows, cols = np.nonzero(~empty)
    faces_seen = face_id[rows, cols]
    # A reported face must at least nearly cover the pixel (tie or near an edge) in the reference.
    plausible = ref.coverage[faces_seen, rows, cols] | (ref.edge_margin[rows, cols] < EDGE_TOL_PX)
    assert plausible.all(), f"faces {faces_seen[~plausible][:5].tolist()} reported where they do not cover"
    tol = TOL[dtype]
    expected_depth = ref.hit_depth[faces_seen, rows, cols]
    # float32 per-pixel arithmetic: a plane seen at grazing angle amplifies rounding by its conditioning
    kappa = _ray_plane_conditioning(verts64, faces[faces_seen], rows, cols, cam)
    depth_tol = np.maximum(tol, 4 * EPS[dtype] * kappa)
    # beyond kappa = 1e5 (a ray within ~0.0006° of the plane) float32 depth means nothing: not checked
    depth_tol[kappa > 1e5] = np.inf
    assert np.all(np.abs(depth[rows, cols] - expected_depth) <= depth_tol * np.abs(expected_depth)), (
        f"depth differs from the reference by up to "
        f"{np.max(np.abs(depth[rows, cols] - expected_depth) / np.abs(expected_depth) / depth_tol):.3g} "
        "times the tolerance"
    )
    np.testing.assert_allclose(bary[rows, cols], ref.hit_bary[faces_seen, rows, cols], rtol=0, atol=tol)
    np.testing.assert_allclose(bary[rows, cols].sum(-1), 1.0, rtol=0, atol=tol)
    return ref


def _ray_plane_conditioning(verts64, face_corners, rows, cols, cam) -> np.ndarray:
    """|r| |N| / |r · N| per pixel for the ray r through its centre and the normal N of its face: the
    relative error of depth = D / (r · N) for a relative error of one unit in r · N's terms."""
    p0, p1, p2 = (verts64[face_corners[:, k]] for k in range(3))
    normal = np.cross(p1 - p0, p2 - p0)
    ray = np.stack(((cols + 0.5 - cam.cx) / cam.fx, (rows + 0.5 - cam.cy) / cam.fy, np.ones(len(rows))), 1)
    along = np.abs((ray * normal).sum(1))
    return np.linalg.norm(ray, axis=1) * np.linalg.norm(normal, axis=1) / np.maximum(along, 1e-300)


def coverage_per_face(verts: torch.Tensor, faces: torch.Tensor, cam: Intrinsics, near: float = 0.05):
    """(F, H, W) bool: the pixels each face covers when rasterised alone (one batched call).

    Batch element f holds every face as its own copy of its three vertices, with all faces but f moved
    wholly behind the camera.
    """
    num_faces = faces.shape[0]
    corners = verts[faces.reshape(-1)].reshape(num_faces, 3, 3)
    alone = torch.eye(num_faces, dtype=torch.bool, device=verts.device)[:, :, None, None]
    behind = torch.tensor([0.0, 0.0, -1.0], dtype=verts.dtype, device=verts.device)
    batch = torch.where(alone, corners[None], behind).reshape(num_faces, 3 * num_faces, 3)
    own_faces = torch.arange(3 * num_faces, device=verts.device).reshape(num_faces, 3)
    frags = rasterize(batch, own_faces, cam, near=near)
    return frags.face_id == torch.arange(num_faces, device=verts.device)[:, None, None]


# A two-face scene for gradchecks: the second face crosses the near plane (0.5) and is clipped, and no
# pixel centre of the 8×6 image lies within 1e-3 px of any edge, so coverage cannot change under the
# finite-difference steps.
GRADCHECK_CAM = Intrinsics(fx=8.0, fy=8.0, cx=4.1, cy=2.9, width=8, height=6)
GRADCHECK_NEAR = 0.5


def gradcheck_scene(device):
    """(verts (6, 3) float64, faces (2, 3)) of the gradcheck scene, checked against the reference."""
    verts = torch.tensor(
        [
            [-0.3, -0.24, 1.03],
            [0.5, -0.24, 1.48],
            [-0.1, 0.41, 0.91],
            [0.04, -0.53, 2.22],
            [0.8, 0.22, 1.91],
            [-0.15, 0.59, -0.6],  # behind the near plane: the second face is clipped
        ],
        dtype=torch.float64,
        device=device,
    )
    faces = torch.tensor([[0, 1, 2], [3, 4, 5]], device=device)
    ref = rasterize_reference(verts.cpu().numpy(), faces.cpu().numpy(), GRADCHECK_CAM, near=GRADCHECK_NEAR)
    assert ref.edge_margin.min() > 1e-3, "the scene must keep every pixel centre away from every edge"
    return verts, faces
