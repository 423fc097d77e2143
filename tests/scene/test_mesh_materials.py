"""Tests of mesh files' own materials (`torchflow.scene.loading`): textures from OBJ/MTL and glTF in a
rendered frame, colour factors, vertex colours, per-face materials, wrap modes, sRGB, mip filtering,
texture transforms, scene-file class tables and the errors."""

from __future__ import annotations

import base64
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from torchflow.camera import Intrinsics
from torchflow.errors import UserError
from torchflow.io import write_png
from torchflow.render import render_image
from torchflow.scene import CameraRig, Lighting, Scene, SceneObject, load_mesh, load_scene
from torchflow.scene.classes import SemanticClass
from torchflow.scene.loading import srgb_to_linear
from torchflow.scene.trajectory import CameraAxes, Static
from torchflow.view import FrameView

pytest.importorskip("trimesh")

ASSETS = Path(__file__).resolve().parents[2] / "scenes" / "assets"
CHECKER = {(0, 0): (200, 50, 30), (0, 1): (30, 160, 90), (1, 0): (40, 60, 220), (1, 1): (230, 230, 230)}
SIZE = (48, 64)


def decode(value: float) -> float:
    """sRGB 8-bit code / 255 -> linear, the closed form of IEC 61966-2-1."""
    return value / 12.92 if value <= 0.04045 else ((value + 0.055) / 1.055) ** 2.4


def looking_down(mesh_file, *, centre=(0.5, 0.5), height=1.0, fx=40.0, extra=None, size=SIZE) -> Scene:
    """A scene of `load_mesh(mesh_file)` seen straight down from `height` above `centre`, lit by an
    ambient light of 1 (the image is the albedo)."""
    asset = load_mesh(mesh_file)
    objects = [SceneObject("asset", asset.mesh, 0)]
    intrinsics = Intrinsics(fx, fx, size[1] / 2, size[0] / 2, size[1], size[0])
    camera = CameraRig(intrinsics, CameraAxes(Static((centre[0], centre[1], height), 0.0, -90.0, 0.0)))
    textures = dict(asset.textures)
    return Scene(tuple(objects), camera, 1, textures=textures, lighting=Lighting(sun=0.0, ambient=1.0))


def ground_point(scene: Scene, row: float, col: float) -> tuple[float, float]:
    """(x, y) where the ray through pixel centre (row, col) meets z = 0."""
    k = scene.intrinsics
    ray = torch.tensor([(col + 0.5 - k.cx) / k.fx, (row + 0.5 - k.cy) / k.fy, 1.0], dtype=torch.float64)
    pose = scene.camera_pose(0)
    direction, origin = pose[:3, :3] @ ray, pose[:3, 3]
    s = -origin[2] / direction[2]
    point = origin + s * direction
    return float(point[0]), float(point[1])


def pixel_of(scene: Scene, x: float, y: float) -> tuple[int, int]:
    """The pixel whose centre sees the ground point (x, y) (nearest pixel)."""
    k = scene.intrinsics
    camera_T_world = torch.linalg.inv(scene.camera_pose(0))
    p = camera_T_world @ torch.tensor([x, y, 0.0, 1.0], dtype=torch.float64)
    return int(math.floor(k.fy * p[1] / p[2] + k.cy)), int(math.floor(k.fx * p[0] / p[2] + k.cx))


def texel(u: float, v: float) -> tuple[float, float, float]:
    """Linear colour of the checker at tile coordinates (u, v), v up (row 0 of the PNG is v = 1)."""
    quadrant = (0 if (v % 1.0) >= 0.5 else 1, 0 if (u % 1.0) < 0.5 else 1)
    return tuple(decode(c / 255) for c in CHECKER[quadrant])


def write_checker(folder: Path, name: str = "checker.png") -> None:
    image = np.zeros((32, 32, 3), np.uint8)
    for (row, col), colour in CHECKER.items():
        image[16 * row : 16 * row + 16, 16 * col : 16 * col + 16] = colour
    write_png(folder / name, image)


def write_obj(folder: Path, *, kd="1 1 1", texture="checker.png", uv=1.0, with_uv=True, name="tile") -> Path:
    """A 1 m tile at z = 0 facing +z with texture coordinates 0 … uv, and its MTL."""
    (folder / f"{name}.mtl").write_text(f"newmtl m\nKd {kd}\n" + (f"map_Kd {texture}\n" if texture else ""))
    corners = f"vt 0 0\nvt {uv} 0\nvt {uv} {uv}\nvt 0 {uv}\n" if with_uv else ""
    faces = "f 1/1 2/2 3/3\nf 1/1 3/3 4/4\n" if with_uv else "f 1 2 3\nf 1 3 4\n"
    (folder / f"{name}.obj").write_text(
        f"mtllib {name}.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n{corners}usemtl m\n{faces}"
    )
    return folder / f"{name}.obj"


def write_gltf(folder: Path, uv, *, sampler=None, transform=None, colours=None, image="checker.png") -> Path:
    """A .gltf tile (1 m at z = 0 facing +z, glTF uv as given: (4, 2), v down) with a base-colour texture;
    its positions in glTF's axes ((x, y, z) here = glTF (z, x, y))."""
    positions = np.array([[0, 0, 0], [0, 0, 1], [1, 0, 1], [1, 0, 0]], np.float32)
    arrays = [positions, np.asarray(uv, np.float32), np.array([0, 1, 2, 0, 2, 3], np.uint16)]
    if colours is not None:
        arrays.append(np.asarray(colours, np.float32))
    blob, views, offset = b"", [], 0
    for a in arrays:
        data = a.tobytes() + b"\0" * (-a.nbytes % 4)
        views.append({"buffer": 0, "byteOffset": offset, "byteLength": a.nbytes})
        blob, offset = blob + data, offset + len(data)
    accessors = [
        {
            "bufferView": 0,
            "componentType": 5126,
            "count": 4,
            "type": "VEC3",
            "min": [0, 0, 0],
            "max": [1, 0, 1],
        },
        {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"},
        {"bufferView": 2, "componentType": 5123, "count": 6, "type": "SCALAR"},
    ]
    attributes = {"POSITION": 0, "TEXCOORD_0": 1}
    if colours is not None:
        accessors.append({"bufferView": 3, "componentType": 5126, "count": 4, "type": "VEC3"})
        attributes["COLOR_0"] = 3
    info = {"index": 0}
    if transform is not None:
        info["extensions"] = {"KHR_texture_transform": transform}
    gltf = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": "tile"}],
        "meshes": [{"primitives": [{"attributes": attributes, "indices": 2, "material": 0}]}],
        "materials": [{"name": "m", "pbrMetallicRoughness": {"baseColorTexture": info}}],
        "textures": [{"source": 0, **({"sampler": 0} if sampler else {})}],
        "samplers": [sampler] if sampler else [],
        "images": [{"uri": image}],
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [
            {
                "byteLength": len(blob),
                "uri": "data:application/octet-stream;base64," + base64.b64encode(blob).decode(),
            }
        ],  # fmt: skip
    }
    if transform is not None:
        gltf["extensionsUsed"] = ["KHR_texture_transform"]
    (folder / "tile.gltf").write_text(json.dumps(gltf))
    return folder / "tile.gltf"


def image_of(scene: Scene, **options) -> torch.Tensor:
    return render_image(FrameView.of(scene, 0), **options)


class TestTexturedFiles:
    @pytest.mark.parametrize(
        ("name", "factor"), [("textured.obj", (1.0, 1.0, 1.0)), ("textured.glb", (1.0, 0.8, 0.6))]
    )
    @pytest.mark.parametrize("supersample", [1, 2])
    def test_quadrant_centres_show_the_texels(self, name, factor, supersample):
        """The committed assets: each quadrant's centre pixel is the texel's sRGB decoded, times the
        file's colour factor (Kd 1, baseColorFactor (1, 0.8, 0.6))."""
        scene = looking_down(ASSETS / name)
        image = image_of(scene, supersample=supersample)
        for u, v in ((0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)):
            row, col = pixel_of(scene, u, v)
            x, y = ground_point(scene, row, col)
            expected = torch.tensor(texel(x, y), dtype=torch.float32) * torch.tensor(factor)
            torch.testing.assert_close(image[:, row, col], expected, atol=2e-5, rtol=0)

    def test_kd_multiplies_the_texture(self, tmp_path):
        write_checker(tmp_path)
        scene = looking_down(write_obj(tmp_path, kd="0.5 0.25 1"))
        image = image_of(scene, supersample=1)
        row, col = pixel_of(scene, 0.25, 0.75)
        expected = torch.tensor(texel(0.25, 0.75)) * torch.tensor([0.5, 0.25, 1.0])
        torch.testing.assert_close(image[:, row, col], expected, atol=2e-5, rtol=0)

    def test_two_materials_map_to_their_faces(self):
        asset = load_mesh(ASSETS / "textured.obj")
        names = dict(zip(sorted(asset.textures), asset.material_names, strict=True))
        centre_x = asset.mesh.verts[asset.mesh.faces].mean(1)[:, 0]
        named = [names[int(m)] for m in asset.mesh.face_material]
        assert named == ["checker" if float(x) < 1 else "paint" for x in centre_x]
        scene = looking_down(ASSETS / "textured.obj", centre=(1.0, 0.5), fx=20.0)
        image = image_of(scene, supersample=1)
        row, col = pixel_of(scene, 1.5, 0.5)
        torch.testing.assert_close(image[:, row, col], torch.tensor([0.6, 0.1, 0.05]), atol=1e-6, rtol=0)
        row, col = pixel_of(scene, 0.75, 0.25)
        torch.testing.assert_close(image[:, row, col], torch.tensor(texel(0.75, 0.25)), atol=2e-5, rtol=0)

    def test_obj_repeats_outside_the_unit_square(self, tmp_path):
        write_checker(tmp_path)
        scene = looking_down(write_obj(tmp_path, uv=2.0))  # the tile shows the texture 2 × 2 times
        image = image_of(scene, supersample=1)
        for x, y in ((0.125, 0.125), (0.625, 0.375), (0.875, 0.875)):
            row, col = pixel_of(scene, x, y)
            expected = torch.tensor(texel(2 * x, 2 * y))
            torch.testing.assert_close(image[:, row, col], expected, atol=2e-5, rtol=0)


class TestWrapModes:
    @pytest.mark.parametrize(
        ("wrap", "expected"),
        [
            ((10497, 10497), lambda s: s % 1.0),  # REPEAT
            ((33071, 33071), lambda s: min(max(s, 0.0), 1.0)),  # CLAMP_TO_EDGE
            ((33648, 33648), lambda s: 1 - abs((s % 2.0) - 1)),  # MIRRORED_REPEAT
        ],
        ids=["repeat", "clamp", "mirror"],
    )
    def test_gltf_sampler(self, tmp_path, wrap, expected):
        """A tile whose glTF uv run from -1 to 2: each pixel shows the texel at the wrapped coordinate."""
        write_checker(tmp_path)
        uv = [[-1.0, 2.0], [2.0, 2.0], [2.0, -1.0], [-1.0, -1.0]]  # glTF v down: (x, y) -> (3x - 1, 2 - 3y)
        scene = looking_down(write_gltf(tmp_path, uv, sampler={"wrapS": wrap[0], "wrapT": wrap[1]}), fx=50.0)
        image = image_of(scene, supersample=1, filter_sigma=0.0)
        checked = 0
        for row in range(2, SIZE[0] - 2, 3):
            for col in range(2, SIZE[1] - 2, 3):
                x, y = ground_point(scene, row, col)
                if not (0 < x < 1 and 0 < y < 1):
                    continue
                s, t = 3 * x - 1, 3 * y - 1  # trimesh's v is 1 - glTF's

                def quadrants(c):
                    return {int(min(expected(c + d), 0.999) * 2) for d in (-0.08, 0.0, 0.08)}

                if len(quadrants(s)) > 1 or len(quadrants(t)) > 1:
                    continue  # near a quadrant edge, where bilinear and mip filtering blend
                colour = texel(min(expected(s), 0.999), min(expected(t), 0.999))
                torch.testing.assert_close(image[:, row, col], torch.tensor(colour), atol=2e-5, rtol=0)
                checked += 1
        assert checked > 20
        assert load_mesh(tmp_path / "tile.gltf").textures[100].wrap == tuple(
            {10497: "repeat", 33071: "clamp", 33648: "mirror"}[w] for w in wrap
        )

    def test_texture_transform(self, tmp_path):
        """KHR_texture_transform: uv' = T(offset) · R(rotation) · S(scale) · uv in glTF's uv."""
        write_checker(tmp_path)
        uv = np.array([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]])
        transform = {"offset": [0.25, -0.5], "rotation": 0.3, "scale": [2.0, 0.5]}
        asset = load_mesh(write_gltf(tmp_path, uv, transform=transform))
        c, s = math.cos(0.3), math.sin(0.3)
        matrix = np.array([[c * 2.0, s * 0.5, 0.25], [-s * 2.0, c * 0.5, -0.5]])
        expected = uv @ matrix[:, :2].T + matrix[:, 2]
        got = asset.mesh.uv.numpy().copy()
        got[:, 1] = 1 - got[:, 1]  # back to glTF's v
        by_position = {tuple(p): k for k, p in enumerate(asset.mesh.verts[:, :2].tolist())}
        order = [by_position[(x, y)] for x, y in ((0, 0), (1, 0), (1, 1), (0, 1))]
        np.testing.assert_allclose(got[order], expected, atol=1e-6)

    def test_faces_by_material_and_node_name(self, tmp_path):
        write_checker(tmp_path)
        asset = load_mesh(write_gltf(tmp_path, [[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]]))
        assert asset.material_names == ("m",) and asset.node_names == ("tile",)
        assert bool(asset.faces_named("m").all()) and bool(asset.faces_named("tile").all())
        assert not bool(asset.faces_named("nothing").any())

    def test_sampling_is_differentiable_in_uv(self):
        from torchflow.render.texturing import MipTexture

        image = torch.rand(3, 4, 4, dtype=torch.float64)
        for wrap in (("mirror", "clamp"), ("clamp", "mirror")):
            texture = MipTexture(image, (1.0, 1.0), wrap=wrap)
            uv = torch.tensor([[1.3, 0.4], [-0.7, 0.6], [2.4, -0.2]], dtype=torch.float64, requires_grad=True)
            level = torch.zeros(3, dtype=torch.float64)
            torch.autograd.gradcheck(lambda p, texture=texture, level=level: texture.sample(p, level), (uv,))

    @pytest.mark.parametrize("wrap", ["repeat", "clamp", "mirror"])
    def test_adaptive_prefilter_continues_as_the_texture_wraps(self, wrap):
        """The k = 4 box pre-filter [1, 2, 2, 2, 1] / 8 at the first column reads columns -2 and -1 as the
        wrap continues the texture: repeat the last two, clamp the first twice, mirror the second, first."""
        from torchflow.render.supersample import box_prefiltered
        from torchflow.render.texturing import MipTexture

        columns = torch.tensor([1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0])
        texture = MipTexture(
            columns.view(1, 1, 8).expand(3, 2, 8).contiguous(), (1.0, 1.0), wrap=(wrap, wrap)
        )
        level = box_prefiltered({0: texture}, 4)[0].levels[0][0, 0, 1:-1, 1:-1]
        before = {"repeat": (64.0, 128.0), "clamp": (1.0, 1.0), "mirror": (2.0, 1.0)}[wrap]
        expected = (before[0] + 2 * before[1] + 2 * 1.0 + 2 * 2.0 + 4.0) / 8
        assert float(level[0, 0]) == pytest.approx(expected)


class TestColours:
    def test_srgb_closed_form(self):
        values = torch.tensor([0.0, 0.04045, 0.5, 1.0], dtype=torch.float64)
        expected = torch.tensor([0.0, 0.04045 / 12.92, (0.555 / 1.055) ** 2.4, 1.0], dtype=torch.float64)
        torch.testing.assert_close(srgb_to_linear(values), expected, atol=1e-15, rtol=0)
        asset = load_mesh(ASSETS / "textured.obj")
        checker = asset.textures[max(asset.textures)].image  # row 0 at v = 0, the PNG's bottom row
        expected = [decode(c / 255) for c in CHECKER[(1, 0)]]
        assert checker[:, 0, 0].tolist() == pytest.approx(expected, abs=1e-7)

    def test_vertex_colours_interpolate(self, tmp_path):
        """Per-vertex colours of a PLY (8-bit sRGB) multiply a white surface, interpolated linearly."""
        codes = [(255, 0, 0), (0, 255, 0), (0, 0, 255), (128, 128, 128)]
        corners = [(0, 0), (1, 0), (1, 1), (0, 1)]
        lines = "\n".join(f"{x} {y} 0 {r} {g} {b}" for (x, y), (r, g, b) in zip(corners, codes, strict=True))
        (tmp_path / "quad.ply").write_text(
            "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
            "property uchar red\nproperty uchar green\nproperty uchar blue\nelement face 2\n"
            f"property list uchar int vertex_indices\nend_header\n{lines}\n3 0 1 2\n3 0 2 3\n"
        )
        scene = looking_down(tmp_path / "quad.ply")
        image = image_of(scene, supersample=1, filter_sigma=0.0)
        linear = torch.tensor([[decode(c / 255) for c in code] for code in codes], dtype=torch.float64)
        for row, col in ((10, 20), (24, 32), (30, 45), (40, 12)):
            x, y = ground_point(scene, row, col)
            if x >= y:
                weights = (1 - x, x - y, y, 0.0)
            else:
                weights = (1 - y, 0.0, x, y - x)
            expected = (torch.tensor(weights, dtype=torch.float64)[:, None] * linear).sum(0)
            torch.testing.assert_close(image[:, row, col].double(), expected, atol=1e-5, rtol=0)

    def test_gltf_colours_are_linear(self, tmp_path):
        write_checker(tmp_path)
        uv = [[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]]
        asset = load_mesh(write_gltf(tmp_path, uv, colours=[[0.5, 0.25, 1.0]] * 4))
        expected = torch.tensor([[0.5, 0.25, 1.0]] * 4, dtype=torch.float64)
        torch.testing.assert_close(asset.mesh.vertex_colour, expected)


class TestMipFiltering:
    def test_fine_texture_far_away_averages_to_its_mean(self, tmp_path):
        """A one-texel black and white checker (64 × 64 texels) repeated 40 times across the tile, seen from
        afar: every pixel covers many texels and shows their mean, 0.5, instead of aliasing to 0 or 1."""
        pattern = ((np.indices((64, 64)).sum(0) % 2) * 255).astype(np.uint8)
        write_png(tmp_path / "fine.png", np.repeat(pattern[:, :, None], 3, 2))
        scene = looking_down(write_obj(tmp_path, texture="fine.png", uv=40.0), height=0.4, fx=30.0)
        image = image_of(scene)
        inner = image[:, 8:-8, 8:-8]
        assert float((inner - 0.5).abs().max()) < 0.02


class TestSceneFiles:
    BASE = """
[scene]
num_frames = 1
[camera]
width = 64
height = 48
fx = 40.0
fy = 40.0
[camera.trajectory]
type = "static"
position = [0.5, 0.5, 1.0]
pitch_deg = -90.0
[lighting]
sun = 0.0
ambient = 1.0
"""

    def test_the_files_materials_without_a_material_key(self, tmp_path):
        text = self.BASE + f'[[objects]]\nname = "a"\nid = 0\nmesh = "{ASSETS / "textured.glb"}"\n'
        (tmp_path / "s.toml").write_text(text)
        scene = load_scene(tmp_path / "s.toml")
        image = image_of(scene, supersample=1)
        row, col = pixel_of(scene, 0.25, 0.25)
        expected = torch.tensor(texel(0.25, 0.25)) * torch.tensor([1.0, 0.8, 0.6])
        torch.testing.assert_close(image[:, row, col], expected, atol=2e-5, rtol=0)

    def test_two_files_get_their_own_material_ids(self, tmp_path):
        parts = "".join(
            f'[[objects]]\nname = "{k}"\nid = {k}\nmesh = "{ASSETS / name}"\n'
            for k, name in enumerate(("textured.obj", "textured.glb", "textured.obj"))
        )
        (tmp_path / "s.toml").write_text(self.BASE + parts)
        scene = load_scene(tmp_path / "s.toml")
        ids = [sorted(set(o.mesh.face_material.tolist())) for o in scene.objects]
        assert ids == [[100, 101], [102], [100, 101]]  # a file read twice keeps its ids
        assert all(i in scene.textures for i in (100, 101, 102))

    def test_classes_by_material_name(self, tmp_path):
        text = self.BASE + (
            f'[[objects]]\nname = "a"\nid = 0\nmesh = "{ASSETS / "textured.obj"}"\n'
            '[objects.classes]\ncheckerx = "vehicle"\n'
        )
        (tmp_path / "s.toml").write_text(text)
        with pytest.raises(UserError, match=r"objects\[0\]\.classes\.checkerx: .*'checker', 'paint'"):
            load_scene(tmp_path / "s.toml")
        (tmp_path / "s.toml").write_text(text.replace("checkerx", "checker"))
        mesh = load_scene(tmp_path / "s.toml").objects[0].mesh
        centre_x = mesh.verts[mesh.faces].mean(1)[:, 0]
        expected = [SemanticClass.CAR if float(x) < 1 else SemanticClass.STATIC for x in centre_x]
        assert mesh.face_class.tolist() == [int(c) for c in expected]


class TestErrors:
    def test_missing_texture_names_mesh_and_image(self, tmp_path):
        obj = write_obj(tmp_path, texture="absent.png")
        with pytest.raises(FileNotFoundError, match=r"tile\.obj.*absent\.png") as caught:
            load_mesh(obj)
        assert isinstance(caught.value, UserError)

    def test_unreadable_texture(self, tmp_path):
        (tmp_path / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
        with pytest.raises(UserError, match=r"tile\.obj.*broken\.png.*cannot be read"):
            load_mesh(write_obj(tmp_path, texture="broken.png"))

    def test_missing_gltf_image(self, tmp_path):
        uv = [[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]]
        with pytest.raises(FileNotFoundError, match=r"tile\.gltf.*nowhere\.png"):
            load_mesh(write_gltf(tmp_path, uv, image="nowhere.png"))

    def test_texture_without_uv(self, tmp_path):
        write_checker(tmp_path)
        with pytest.raises(UserError, match=r"tile\.obj.*a texture .*checker\.png.* no texture coordinates"):
            load_mesh(write_obj(tmp_path, with_uv=False))

    def test_missing_material_library(self, tmp_path):
        obj = write_obj(tmp_path)
        (tmp_path / "tile.mtl").unlink()
        with pytest.raises(FileNotFoundError, match=r"tile\.obj.*material library.*tile\.mtl"):
            load_mesh(obj)

    def test_in_a_scene_file_the_key_is_named(self, tmp_path):
        obj = write_obj(tmp_path, texture="absent.png")
        (tmp_path / "s.toml").write_text(
            TestSceneFiles.BASE + f'[[objects]]\nname = "a"\nid = 0\nmesh = "{obj.name}"\n'
        )
        with pytest.raises(UserError, match=r"s\.toml: objects\[0\]\.mesh: .*absent\.png"):
            load_scene(tmp_path / "s.toml")

    def test_first_material(self):
        with pytest.raises(UserError, match="first_material"):
            load_mesh(ASSETS / "textured.obj", first_material=-1)
        assert sorted(load_mesh(ASSETS / "textured.obj", first_material=7).textures) == [7, 8]


def test_the_shipped_scene_file():
    """scenes/textured.toml: the files' materials, the class table by material name and `class`."""
    scene = load_scene(ASSETS.parent / "textured.toml")
    tiles, sign = scene.objects[1].mesh, scene.objects[2].mesh
    assert sorted(set(tiles.face_material.tolist())) == [100, 101]
    assert set(sign.face_material.tolist()) == {102}
    paint = scene.textures[100].image  # textured.obj's first material, "paint": Kd, one texel
    assert paint.shape == (3, 1, 1) and paint.view(3).tolist() == pytest.approx([0.6, 0.1, 0.05])
    classes = {int(m): set() for m in tiles.face_material}
    for m, c in zip(tiles.face_material.tolist(), tiles.face_class.tolist(), strict=True):
        classes[m].add(c)
    assert classes == {100: {int(SemanticClass.CAR)}, 101: {int(SemanticClass.BUILDING)}}
    assert set(sign.face_class.tolist()) == {int(SemanticClass.STATIC)}


def test_the_docs_picture_is_what_its_script_makes():
    """docs/images/textured.png: the pixels its script makes now, and its command printed beside it."""
    import importlib.util

    from PIL import Image

    docs = ASSETS.parents[1] / "docs"
    spec = importlib.util.spec_from_file_location("figure_textured", docs / "images" / "textured.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    committed = np.asarray(Image.open(docs / "images" / "textured.png").convert("RGB"))
    assert np.array_equal(np.asarray(module.strip()), committed), "stale: python3 docs/images/textured.py"
    page = (docs / "mesh-files.md").read_text(encoding="utf-8")
    assert "images/textured.png)" in page
    assert "python3 docs/images/textured.py --out docs/images/textured.png" in page


def test_a_file_texture_is_made_once():
    """Loading a mesh file twice gives the same Texture objects (so the same mip pyramid and atlas)."""
    first, second = load_mesh(ASSETS / "textured.obj"), load_mesh(ASSETS / "textured.obj")
    assert first.textures[101] is second.textures[101]


def test_a_textured_frame_is_differentiable_in_the_camera_pose():
    """The image of a file texture has a finite, non-zero gradient in the camera pose (through the
    barycentrics, the interpolated uv and the bilinear weights of the same atlas lookups)."""
    scene = looking_down(ASSETS / "textured.obj", size=(24, 32), fx=20.0)
    pose = scene.camera_pose(0).clone().requires_grad_(True)
    image = render_image(FrameView.of(scene, 0, camera_pose=pose), supersample=1)
    (image * torch.rand_like(image)).sum().backward()
    assert bool(torch.isfinite(pose.grad).all()) and float(pose.grad[:3, 3].abs().sum()) > 0
