"""Images of deforming objects: surfaces for anti-aliasing and silhouette welding follow the deformation."""

from __future__ import annotations

import torch

from torchflow.camera import Intrinsics
from torchflow.render import render_image
from torchflow.render.refine import refine_mask, surface_ids, surface_map
from torchflow.scene import primitives
from torchflow.scene.deformation import VertexAnimation
from torchflow.scene.mesh import Mesh
from torchflow.scene.scene import CameraRig, Scene, SceneObject
from torchflow.scene.textures import Texture
from torchflow.scene.trajectory import CameraAxes, Static
from torchflow.view import FrameView

CAM = Intrinsics(fx=60.0, fy=60.0, cx=32.0, cy=24.0, width=64, height=48)
RIG = CameraRig(CAM, CameraAxes(Static((0.0, 0.0, 1.2))))
TEXTURES = {0: Texture(torch.rand(3, 32, 32, generator=torch.Generator().manual_seed(5)), (1.0, 1.0))}


def ground() -> SceneObject:
    return SceneObject(
        "ground", primitives.grid((-5.0, -20.0, 0.0), (40.0, 0.0, 0.0), (0.0, 40.0, 0.0), 4, 4), 0
    )


def sheet() -> Mesh:
    """A vertical 4 m × 2 m sheet 6 m ahead, 4 × 2 quads, all in one plane at rest."""
    return primitives.grid((6.0, 2.0, 0.2), (0.0, -4.0, 0.0), (0.0, 0.0, 2.0), 4, 2)


def folded(mesh: Mesh) -> VertexAnimation:
    """The sheet at rest at t = 0, folded along its middle column (y = 0) by t = 0.1 s."""
    rest = mesh.verts
    fold = rest.clone()
    fold[:, 0] += 0.8 * rest[:, 1].abs()
    return VertexAnimation([0.0, 0.1], torch.stack((rest, fold)))


def test_non_rigid_faces_are_surfaces_of_their_own():
    mesh = sheet()
    rigid = Scene((ground(), SceneObject("sheet", mesh, 1)), RIG, 2)
    deforming = Scene((ground(), SceneObject("sheet", mesh, 1, deformation=folded(mesh))), RIG, 2)
    before, after = surface_ids(rigid.geometry), surface_ids(deforming.geometry)
    on_sheet = deforming.geometry.face_slot == 1
    assert before[on_sheet].unique().numel() == 1  # one plane at rest
    assert after[on_sheet].unique().numel() == int(on_sheet.sum())  # each face alone
    assert not bool(torch.isin(after[on_sheet], after[~on_sheet]).any())
    # the rigid faces keep their grouping: the same partition as without the deformation
    ground_before, ground_after = before[~on_sheet], after[~on_sheet]
    assert torch.equal(
        ground_before[:, None] == ground_before[None], ground_after[:, None] == ground_after[None]
    )


def test_a_fold_is_refined_where_it_shows():
    mesh = sheet()
    scene = Scene((ground(), SceneObject("sheet", mesh, 1, deformation=folded(mesh))), RIG, 2, fps=10.0)
    fragments = FrameView.of(scene, 1).fragments()
    surfaces = surface_ids(scene.geometry)
    marked = refine_mask(fragments, surfaces)
    # pixels whose whole 3 × 3 neighbourhood sees the sheet are marked only by seams between its faces
    on_sheet = (fragments.object_id[0] == 1).float()
    inner = torch.nn.functional.avg_pool2d(on_sheet[None, None], 3, 1, 1)[0, 0] == 1
    assert bool((marked & inner).any())
    # the fold itself: the column of pixels where the two halves meet (y = 0 at x = 6 m: u = cx) is marked
    column = int(CAM.cx)
    rows = inner[:, column - 1 : column + 1].all(1)
    assert bool(marked[rows, column - 1 : column + 1].all())
    assert surface_map(fragments, surfaces)[inner].unique().numel() > 2


def torn(verts_at_rest: torch.Tensor) -> torch.Tensor:
    """The two-quad sheet with its right quad moved 1 m back along x (a tear along the shared edge)."""
    moved = verts_at_rest.clone()
    moved[4:, 0] += 1.0
    return moved


def test_silhouettes_weld_only_vertices_that_stay_together():
    # two quads whose shared edge has its own vertices in each quad, at the same rest positions
    left = primitives.grid((6.0, 2.5, 0.3), (0.0, -1.5, 0.0), (0.0, 0.0, 1.5), 1, 1)
    right = primitives.grid((6.0, 1.0, 0.3), (0.0, -1.5, 0.0), (0.0, 0.0, 1.5), 1, 1)
    both = Mesh.concatenate([left, right])
    keys = torch.stack((both.verts, torn(both.verts)))
    tearing = SceneObject("sheet", both, 1, deformation=VertexAnimation([0.0, 0.1], keys))
    deformed = Scene((ground(), tearing), RIG, 2, fps=10.0, textures=TEXTURES)
    # the same torn geometry given at rest: nothing there to weld across the tear
    sheet_at_rest = SceneObject("sheet", Mesh(keys[1], both.faces, both.uv), 1)
    at_rest = Scene((ground(), sheet_at_rest), RIG, 2, textures=TEXTURES)
    view, same = FrameView.of(deformed, 1), FrameView.of(at_rest, 0)
    assert torch.equal(view.verts, same.verts)
    image = render_image(view, supersample=2, silhouettes=True)
    assert torch.equal(image, render_image(same, supersample=2, silhouettes=True))
