"""Tests of the batched box builder and of the street's buildings against per-box, per-draw references."""

from __future__ import annotations

import pytest
import torch

from torchflow.scene import primitives
from torchflow.scene.materials import FACADES
from torchflow.scene.mesh import Mesh
from torchflow.scene.urban import StreetLayout, _ground, street


def _random_boxes(seed: int, n: int):
    gen = torch.Generator().manual_seed(seed)
    centres = (torch.rand(n, 3, generator=gen, dtype=torch.float64) - 0.5) * 200
    sizes = 0.1 + torch.rand(n, 3, generator=gen, dtype=torch.float64) * 20
    materials = torch.randint(0, 9, (n,), generator=gen)
    return centres, sizes, materials


class TestBoxes:
    @pytest.mark.parametrize("bottom", [True, False])
    def test_closed_form_corners_uv_and_outward_normals(self, bottom):
        centres, sizes, materials = _random_boxes(0, 5)
        mesh = primitives.boxes(centres, sizes, materials, bottom=bottom)
        sides = 6 if bottom else 5
        assert mesh.verts.shape == (5 * 4 * sides, 3) and mesh.faces.shape == (5 * 2 * sides, 3)
        assert torch.equal(mesh.face_material, materials.repeat_interleave(2 * sides))
        tri = mesh.verts[mesh.faces]  # F×3×3
        owner = torch.arange(5).repeat_interleave(2 * sides)
        # Every vertex is a corner c ± s/2 of its own box.
        vert_owner = torch.arange(5).repeat_interleave(4 * sides)
        offset = (mesh.verts - centres[vert_owner]).abs()
        torch.testing.assert_close(offset, (sizes / 2)[vert_owner], rtol=0, atol=1e-12)
        # Normals point away from the box centre, and the areas add up to the box's surface.
        normal = torch.linalg.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        assert ((normal * (tri.mean(1) - centres[owner])).sum(1) > 0).all()
        area = torch.zeros(5, dtype=torch.float64).index_add_(0, owner, normal.norm(dim=1) / 2)
        sx, sy, sz = sizes.unbind(1)
        expected = 2 * (sx * sy + sy * sz + sz * sx) - (0 if bottom else sx * sy)
        torch.testing.assert_close(area, expected)
        # uv is metres across each side: its extent equals the side's two edge lengths.
        uv = mesh.uv.view(5, sides, 4, 2)
        quad = mesh.verts.view(5, sides, 4, 3)
        torch.testing.assert_close(uv[:, :, 2, 0], (quad[:, :, 1] - quad[:, :, 0]).norm(dim=-1))
        torch.testing.assert_close(uv[:, :, 2, 1], (quad[:, :, 3] - quad[:, :, 0]).norm(dim=-1))

    def test_equals_concatenated_single_boxes(self):
        centres, sizes, materials = _random_boxes(1, 7)
        many = primitives.boxes(centres, sizes, materials, bottom=False)
        singles = Mesh.concatenate(
            [
                primitives.box(c, s, int(m), bottom=False)
                for c, s, m in zip(centres, sizes, materials, strict=True)
            ]
        )
        for name in ("verts", "faces", "uv", "face_material"):
            assert torch.equal(getattr(many, name), getattr(singles, name)), name

    def test_bad_shapes(self):
        with pytest.raises(ValueError, match="centers"):
            primitives.boxes([[0.0, 0.0]], [[1.0, 1.0, 1.0]], [0])
        with pytest.raises(ValueError, match="materials"):
            primitives.boxes([[0.0, 0.0, 0.0]], [[1.0, 1.0, 1.0]], [0, 1])


def _reference_buildings(layout: StreetLayout, seed: int) -> Mesh:
    """The street's buildings drawn one uniform at a time and built one box at a time."""
    gen = torch.Generator().manual_seed(seed)

    def draw(low_high):
        return low_high[0] + (low_high[1] - low_high[0]) * float(torch.rand((), generator=gen))

    cross_lo = layout.cross_x - layout.cross_width / 2
    cross_hi = layout.cross_x + layout.cross_width / 2
    parts = []
    for side in (1.0, -1.0):
        x = 0.0
        while x < layout.length - 20:
            width = draw(layout.building_width)
            if x < cross_hi + 2 and x + width > cross_lo - 2:
                x = cross_hi + 2
                continue
            depth, height = draw(layout.building_depth), draw(layout.building_height)
            y_front = side * (layout.half_road + layout.sidewalk + layout.setback)
            centre = (x + width / 2, y_front + side * depth / 2, height / 2)
            facade = FACADES[(11 + len(parts)) % len(FACADES)]
            parts.append(primitives.box(centre, (width, depth, height), facade))
            x += width + draw(layout.building_gap)
    return Mesh.concatenate(parts)


class TestStreet:
    @pytest.mark.parametrize(
        ("layout", "seed"),
        [
            (StreetLayout(), 0),
            (StreetLayout(), 977),
            (StreetLayout(length=400.0, building_gap=(0.0, 0.1)), 3),
        ],
    )
    def test_buildings_match_single_draw_reference(self, layout, seed):
        mesh = street(layout, seed=seed)
        ground = _ground(layout)
        reference = _reference_buildings(layout, seed)
        v0, f0 = ground.verts.shape[0], ground.faces.shape[0]
        assert torch.equal(mesh.verts[:v0], ground.verts) and torch.equal(mesh.verts[v0:], reference.verts)
        assert torch.equal(mesh.faces[f0:] - v0, reference.faces)
        assert torch.equal(mesh.uv[v0:], reference.uv)
        assert torch.equal(mesh.face_material[f0:], reference.face_material)
        # every building is a closed box, one solid each; the ground is open
        assert torch.equal(mesh.face_solid[f0:], reference.face_solid)
        assert bool((mesh.face_solid[:f0] == -1).all()) and mesh.num_solids == reference.faces.shape[0] // 12

    def test_seeds_differ_and_repeat(self):
        assert torch.equal(street(seed=5).verts, street(seed=5).verts)
        assert not torch.equal(street(seed=5).verts, street(seed=6).verts)

    def test_short_street_has_no_buildings(self):
        layout = StreetLayout(length=15.0, cross_x=5.0)
        assert torch.equal(street(layout).verts, _ground(layout).verts)
