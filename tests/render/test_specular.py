"""Materials: the Blinn-Phong highlight and the wet road against their closed form, the same factor in
every supersampling path, and unchanged ground truth."""

from __future__ import annotations

import math

import pytest
import torch

from torchflow.render import render_image
from torchflow.render.specular import (
    DEFAULT_MATERIALS,
    WET_DARKENING,
    WET_SPECULAR,
    blinn_phong,
    material_tables,
)
from torchflow.scene import Materials
from torchflow.scene.materials import Material
from torchflow.scene.presets import paper_sequence
from torchflow.truth import OUTPUTS, STEREO_OUTPUTS, render_pair
from torchflow.view import FrameView

SIZE = dict(width=96, height=72)
SHARP = dict(supersample=1, filter_sigma=0.0)
TRUTH = tuple(sorted(n for n in OUTPUTS.keys() - STEREO_OUTPUTS if not n.startswith("image")))


@pytest.fixture(scope="module")
def scene():
    return paper_sequence("complex-S4T4", size=(SIZE["height"], SIZE["width"]))


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(
        torch.equal(a[k].nan_to_num(7.0), b[k].nan_to_num(7.0))
        if isinstance(a[k], torch.Tensor)
        else a[k] == b[k]
        for k in a
        if not isinstance(a[k], dict)
    )


class TestBlinnPhong:
    def test_mirror_direction_is_the_peak(self):
        # a plane facing the camera along the optical axis, the sun behind the camera: h = n
        n = (torch.zeros(1), torch.zeros(1), -torch.ones(1))
        sun = torch.tensor([0.0, 0.0, -1.0], dtype=torch.float64)
        assert blinn_phong(n, torch.zeros(1), torch.zeros(1), sun, 64.0).item() == pytest.approx(1.0)

    def test_against_the_half_vector(self):
        torch.manual_seed(0)
        normal = torch.nn.functional.normalize(torch.randn(50, 3, dtype=torch.float64), dim=1)
        rx, ry = torch.randn(50, dtype=torch.float64) * 0.3, torch.randn(50, dtype=torch.float64) * 0.3
        sun = torch.nn.functional.normalize(torch.tensor([-0.3, -0.8, -0.5], dtype=torch.float64), dim=0)
        view = -torch.nn.functional.normalize(torch.stack((rx, ry, torch.ones(50, dtype=torch.float64)), 1))
        half = torch.nn.functional.normalize(view + sun, dim=1)
        expected = (normal * half).sum(1).clamp(min=0) ** 20.0
        got = blinn_phong(tuple(normal.T), rx, ry, sun, 20.0)
        torch.testing.assert_close(got, expected, rtol=1e-12, atol=1e-12)

    def test_material_tables(self):
        face_material = torch.tensor([Material.PAINT, Material.GLASS, Material.ROAD, Material.FACADE,
                                      Material.ROAD_PLAIN, Material.PAINT_2])  # fmt: skip
        albedo, strength = material_tables(
            face_material, Materials(specular=0.7, wet_road=0.5), torch.float64
        )
        wet = 1 - WET_DARKENING * 0.5
        assert albedo.tolist() == pytest.approx([1, 1, wet, 1, wet, 1])
        assert strength.tolist() == pytest.approx([0.7, 0.7, 0.5 * WET_SPECULAR, 0, 0.5 * WET_SPECULAR, 0.7])


class TestMaterialsImage:
    def test_closed_form_per_pixel(self, scene):
        """on = a · plain + k_s · sun · max(0, n · h)^s · [n · l > 0] at every unclamped pixel."""
        materials = Materials(specular=0.8, shininess=8.0, wet_road=0.6)
        view = FrameView.of(scene, 3, dtype=torch.float64)
        plain = render_image(view, **SHARP)
        on = render_image(
            FrameView.of(scene.with_factors(materials=materials), 3, dtype=torch.float64), **SHARP
        )
        fragments = view.fragments()
        face = fragments.face_id[0]
        covered = face >= 0
        p0, p1, p2 = (view.verts[view.faces[:, k]] for k in range(3))
        normal = torch.nn.functional.normalize(torch.linalg.cross(p1 - p0, p2 - p0), dim=1)
        normal = torch.where((normal * p0).sum(1, keepdim=True) > 0, -normal, normal)
        sun = torch.tensor(scene.lighting.sun_direction, dtype=torch.float64)
        sun = view.camera_T_world[:3, :3] @ (sun / sun.norm())
        rx, ry = view.intrinsics.pixel_rays(torch.float64)
        ray = torch.stack((rx.expand(SIZE["height"], -1), ry[:, None].expand(-1, SIZE["width"])), -1)
        ray = torch.cat((ray, torch.ones_like(ray[..., :1])), -1)
        half = torch.nn.functional.normalize(sun - torch.nn.functional.normalize(ray, dim=-1), dim=-1)
        n = normal[face.clamp(min=0)]
        albedo, strength = material_tables(view.geometry.face_material, materials, torch.float64)
        lit = ((n @ sun) > 0).double()
        highlight = strength[face.clamp(min=0)] * scene.lighting.sun * lit
        highlight = highlight * (n * half).sum(-1).clamp(min=0) ** materials.shininess
        expected = albedo[face.clamp(min=0)] * plain + highlight
        check = covered & (plain < 1).all(0) & (expected < 1).all(0)
        assert int(check.sum()) > 0.8 * int(covered.sum())
        torch.testing.assert_close(on[:, check], expected[:, check], rtol=0, atol=1e-9)
        glossy = highlight > 1e-3
        assert int((glossy & check).sum()) > 10  # the scene shows highlights
        assert torch.equal(on[:, ~covered], plain[:, ~covered])  # the sky is not a material

    def test_matte_materials_unchanged(self, scene):
        """The highlight shows on glossy materials only: a facade keeps its Lambertian colour."""
        on = scene.with_factors(materials=Materials(specular=1.0, shininess=4.0))
        image = render_image(FrameView.of(on, 0), **SHARP)
        plain = render_image(FrameView.of(scene, 0), **SHARP)
        facade = torch.isin(
            FrameView.of(scene, 0).geometry.face_material, torch.tensor([int(Material.FACADE)])
        )
        face = FrameView.of(scene, 0).fragments().face_id[0]
        matte = facade[face.clamp(min=0)] & (face >= 0)
        torch.testing.assert_close(image[:, matte], plain[:, matte], rtol=0, atol=1e-6)
        assert float((image - plain).abs().max()) > 0.05

    @pytest.mark.parametrize("supersample", (2, 4))
    def test_every_supersampling_path(self, scene, supersample):
        """The highlight is the same factor in the 1×, adaptive and full paths: the change it makes
        agrees between adaptive and full supersampling as closely as the plain images do."""
        on = scene.with_factors(materials=DEFAULT_MATERIALS)
        images = {}
        for key, sc in (("plain", scene), ("on", on)):
            for mode in ("adaptive", "full"):
                view = FrameView.of(sc, 2)
                images[key, mode] = render_image(view, supersample=supersample, supersample_mode=mode)
        change = {mode: images["on", mode] - images["plain", mode] for mode in ("adaptive", "full")}
        assert float(change["full"].abs().max()) > 0.05
        assert float((change["adaptive"] - change["full"]).abs().mean()) < 2e-3

    def test_off_is_bit_identical(self, scene):
        off = scene.with_factors(materials=Materials(specular=0.0, shininess=3.0, wet_road=0.0))
        for mode, k in (("adaptive", 1), ("adaptive", 2), ("full", 2)):
            a = render_image(FrameView.of(scene, 1), supersample=k, supersample_mode=mode)
            b = render_image(FrameView.of(off, 1), supersample=k, supersample_mode=mode)
            assert torch.equal(a, b)


class TestGroundTruth:
    @pytest.mark.parametrize("materials", (DEFAULT_MATERIALS, Materials(wet_road=1.0)))
    def test_bit_identical_with_factor(self, scene, materials):
        on = scene.with_factors(materials=materials)
        truth = render_pair(scene, 1, outputs=TRUTH)
        with_images = render_pair(on, 1, outputs=(*TRUTH, "image1", "image2"))
        assert _same({k: with_images[k] for k in truth}, truth)
        assert not torch.equal(with_images["image1"], render_pair(scene, 1, outputs=("image1",))["image1"])
        assert math.isfinite(float(with_images["image1"].sum()))
