"""scenes/street.toml: a curved street with a junction and all of the street content, and its ground truth
against the independent float64 ray-traced reference of tests/truth (tests/raster/reference.py's raster
and tests/truth/test_occlusion.py's every-face occlusion rule, as tests/truth/test_deforming.py uses them).

The reference is given only the faces that can matter: a face whose three corners lie outside one plane of
the view frustum (the near plane or a side of the image, padded by 2 px) of the camera at t covers no
pixel of frame t, and outside one plane of the camera at t + 1 it meets no ray from that camera to a point
in its image beyond the near plane; a face kept by either camera is given to both.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from tests.raster.reference import rasterize_reference
from tests.truth.test_occlusion import every_face_reference
from torchflow.camera import Intrinsics
from torchflow.scene import load_scene
from torchflow.scene.classes import SemanticClass
from torchflow.scene.paths import LanePath
from torchflow.scene.random_scenes import RandomRanges, random_pair
from torchflow.truth import MASK_BEHIND, MASK_LEAVES, MASK_OCCLUDED, MASK_SKY, MASK_VALID, render_pair

STREET = Path(__file__).resolve().parents[2] / "scenes" / "street.toml"
# A 64 × 48 window with a 15° field of view down the road ahead: the reference sees ~1500 faces.
CAM = Intrinsics(fx=240.0, fy=240.0, cx=32.0, cy=24.0, width=64, height=48)
NEAR = 0.05
TOLERANCE = 1e-3
EDGE_PX = 1e-3  # a pixel centre this close to a face's edge is a raster near-tie
MARGIN = 1e-4  # a moved point this close (barycentrics, relative depth, border) to a decision is a near-tie


@pytest.fixture(scope="module")
def street():
    return load_scene(STREET)


def camera_space(scene, frame: float) -> tuple[np.ndarray, np.ndarray]:
    """(V, 3) float64 camera-space vertices and (F, 3) faces of a frame, by a pinhole written here."""
    verts, faces, _ = scene.world_triangles(frame)
    world_T_camera = scene.camera_pose(frame).numpy()
    return (verts.numpy() - world_T_camera[:3, 3]) @ world_T_camera[:3, :3], faces.numpy()


def in_frustum(verts: np.ndarray, faces: np.ndarray, cam: Intrinsics, pad: float = 2.0) -> np.ndarray:
    """(F,) bool: the face is not wholly outside one plane of the (padded) view frustum."""
    x, y, z = np.moveaxis(verts[faces], -1, 0)  # each F×3
    planes = (z - NEAR, cam.fx * x + (cam.cx + pad) * z, (cam.width - cam.cx + pad) * z - cam.fx * x,
              cam.fy * y + (cam.cy + pad) * z, (cam.height - cam.cy + pad) * z - cam.fy * y)  # fmt: skip
    return ~np.any([np.all(p < 0, axis=1) for p in planes], axis=0)


def reference_pair(scene, frame: int, cam: Intrinsics = CAM) -> dict:
    """Face ids, mask codes and flow from `frame` to `frame + 1` per pixel, and where they are sure."""
    verts0, faces = camera_space(scene, frame)
    verts1, _ = camera_space(scene, frame + 1)
    kept = np.nonzero(in_frustum(verts0, faces, cam) | in_frustum(verts1, faces, cam))[0]
    raster = rasterize_reference(verts0, faces[kept], cam, near=NEAR)
    rows, cols = np.nonzero(raster.face_id >= 0)
    local = raster.face_id[rows, cols]
    bary = raster.bary[rows, cols]
    point = np.einsum("nk,nkc->nc", bary, verts0[faces[kept][local]])
    moved = np.einsum("nk,nkc->nc", bary, verts1[faces[kept][local]])

    def project(p):
        return cam.fx * p[:, 0] / p[:, 2] + cam.cx, cam.fy * p[:, 1] / p[:, 2] + cam.cy

    u, v = project(moved)
    z = moved[:, 2]
    behind = z < NEAR
    inside = (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
    candidates = ~behind & inside
    shape = (1, len(z))
    surely, possibly = every_face_reference(
        torch.from_numpy(verts1), torch.from_numpy(faces[kept]), cam, torch.from_numpy(local).view(shape),
        *(torch.from_numpy(np.where(candidates, t, 1.0)).view(shape) for t in (u, v, z)),
        torch.from_numpy(candidates).view(shape), TOLERANCE, NEAR, margin=MARGIN,
    )  # fmt: skip
    surely, possibly = surely.view(-1).numpy(), possibly.view(-1).numpy()
    border = np.minimum.reduce([u, cam.width - u, v, cam.height - v])
    codes = np.where(behind, MASK_BEHIND, np.where(~inside, MASK_LEAVES, np.where(surely, MASK_OCCLUDED, 0)))
    sure_point = (surely == possibly) & (np.abs(z - NEAR) > MARGIN) & (behind | (np.abs(border) > MARGIN))
    mask = np.full(raster.face_id.shape, MASK_SKY, dtype=np.int64)
    mask[rows, cols] = codes
    sure = np.ones(raster.face_id.shape, dtype=bool)
    sure[rows, cols] = sure_point
    sure &= (raster.edge_margin > EDGE_PX) & (raster.depth_gap > 1e-6)
    face_id = np.full(raster.face_id.shape, -1, dtype=np.int64)
    face_id[rows, cols] = kept[local]
    u0, v0 = project(point)
    flow = np.full((2, *raster.face_id.shape), np.nan)
    flow[0, rows, cols], flow[1, rows, cols] = u - u0, v - v0
    return {"face_id": face_id, "mask": mask, "sure": sure, "flow": flow}


def test_it_loads_with_the_content(street):
    assert street.num_frames >= 48
    assert street.geometry.faces.shape[0] >= 20_000
    kinds = {o.name.split("-")[0] for o in street.objects}
    assert {"car", "van", "bus", "truck", "parked", "tree", "walker", "cyclist", "tiles", "board"} <= kinds
    assert street.lighting.environment is not None
    assert street.deforming and street.moving_objects
    # the camera drives the lane of the main road round the bend and over the junction
    assert isinstance(street.camera.trajectory.body, LanePath)
    path = street.camera.trajectory.body
    assert path.arc_length(0.0) < 20.0 and path.arc_length(street.time(street.num_frames - 1)) > 53.0


def test_the_class_map_shows_the_street_content(street):
    scene = street.with_intrinsics(street.intrinsics.scaled((72, 96)))
    found = set()
    for frame in (0, 80, 120):
        ids = render_pair(scene, frame, outputs=("class_id",), supersample=1)["class_id"]
        found |= set(torch.unique(ids).tolist())
    expected = {SemanticClass[name] for name in (
        "ROAD", "SIDEWALK", "BUILDING", "SKY", "LANE_MARKING", "CAR", "BUS", "TRUCK", "PERSON", "VEGETATION",
        "POLE", "TRAFFIC_LIGHT", "TRAFFIC_SIGN")}  # fmt: skip
    missing = {c.name for c in expected if int(c) not in found}
    assert not missing, f"classes not seen: {sorted(missing)}"


@pytest.mark.parametrize("frame", [45])
def test_ground_truth_against_the_reference(street, frame):
    scene = street.with_intrinsics(CAM)
    pair = render_pair(scene, frame, outputs=("flow", "mask", "face_id"), supersample=1)
    reference = reference_pair(scene, frame)
    sure = torch.from_numpy(reference["sure"])
    assert float(sure.float().mean()) > 0.9
    assert torch.equal(pair["face_id"][sure], torch.from_numpy(reference["face_id"])[sure])
    codes = torch.from_numpy(reference["mask"]).to(pair["mask"].dtype)
    wrong = sure & (pair["mask"] != codes)
    assert not bool(wrong.any()), f"{int(wrong.sum())} mask codes differ from the reference"
    assert bool((sure & (codes == MASK_OCCLUDED)).any()) and bool((sure & (codes == MASK_LEAVES)).any())
    valid = sure & (codes == MASK_VALID)
    error = (pair["flow"].double() - torch.from_numpy(reference["flow"])).abs().amax(0)[valid]
    assert float(error.max()) < 2e-3, f"flow differs by {float(error.max())} px"
    # the pair sees moving vehicles (with rolling wheels), a deforming person and the static street
    slots = scene.geometry.face_slot[pair["face_id"][valid]]
    names = {scene.objects[int(k)].name for k in torch.unique(slots)}
    assert {"road", "van-turning-left", "walker-right-arm"} <= names, names


@pytest.mark.parametrize("index", [3])  # a T junction, the camera turning left, people walking
def test_the_default_random_preset_against_the_reference(index):
    scene, frame, _ = random_pair(0, index, RandomRanges(), (CAM.height, CAM.width))
    scene = scene.with_intrinsics(CAM)
    pair = render_pair(scene, frame, outputs=("flow", "mask", "face_id"), supersample=1)
    reference = reference_pair(scene, frame)
    sure = torch.from_numpy(reference["sure"])
    assert float(sure.float().mean()) > 0.9
    assert torch.equal(pair["face_id"][sure], torch.from_numpy(reference["face_id"])[sure])
    codes = torch.from_numpy(reference["mask"]).to(pair["mask"].dtype)
    assert not bool((sure & (pair["mask"] != codes)).any())
    valid = sure & (codes == MASK_VALID)
    error = (pair["flow"].double() - torch.from_numpy(reference["flow"])).abs().amax(0)[valid]
    assert float(error.max()) < 2e-3, f"flow differs by {float(error.max())} px"
    classes = scene.geometry.face_class[pair["face_id"][valid]]
    assert len(torch.unique(classes)) >= 4  # the street and some of its content, not an empty view
