"""Tests of `torchflow.scene.load_scene`: the shipped scene files, geometry, trajectories and errors."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from torchflow.raster import rasterize
from torchflow.scene import load_scene, transforms
from torchflow.scene.lighting import Lighting
from torchflow.scene.loading import scene_files as files
from torchflow.scene.materials import Material
from torchflow.scene.presets import paper_sequence

SCENES = Path(__file__).resolve().parents[2] / "scenes"

BASE = """
[scene]
fps = 24.0
num_frames = 3

[camera]
width = 64
height = 48
focal_mm = 35.0
sensor_width_mm = 36.0

[camera.trajectory]
type = "onboard"
speed = 1.0

[[objects]]
name = "ground"
id = 0
kind = "grid"
corner = [0.0, -5.0, 0.0]
edge_u = [10.0, 0.0, 0.0]
edge_v = [0.0, 10.0, 0.0]

[[objects]]
name = "box"
id = 1
kind = "box"
center = [5.0, 0.0, 0.5]
size = [1.0, 1.0, 1.0]

[objects.trajectory]
type = "constant_velocity"
start = [0.0, 0.0, 0.0]
velocity = [1.0, 0.0, 0.0]
"""


def write(tmp_path: Path, text: str, name: str = "broken.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def edited(old: str, new: str) -> str:
    assert old in BASE, old
    return BASE.replace(old, new, 1)


def with_object(body: str) -> str:
    return BASE + '\n[[objects]]\nname = "extra"\nid = 2\n' + body


@pytest.fixture(scope="module")
def urban():
    return load_scene(SCENES / "urban.toml"), paper_sequence("complex-S1T1")


class TestUrbanFile:
    def test_same_scene_as_preset(self, urban):
        loaded, preset = urban
        assert (loaded.num_frames, loaded.fps, loaded.name) == (preset.num_frames, preset.fps, preset.name)
        assert (
            loaded.intrinsics == preset.intrinsics
            and loaded.lighting == preset.lighting
            and loaded.meta == preset.meta
        )
        # the same textures: the procedural ones with road texture T1
        assert loaded.textures.keys() == preset.textures.keys()
        assert all(loaded.textures[m] is preset.textures[m] for m in preset.textures)
        assert [(o.name, o.object_id) for o in loaded.objects] == [
            (o.name, o.object_id) for o in preset.objects
        ]

    @pytest.mark.parametrize("frame", [0, 9])
    def test_world_triangles(self, urban, frame):
        (verts, faces, face_object), (verts_ref, faces_ref, face_object_ref) = (
            s.world_triangles(frame) for s in urban
        )
        torch.testing.assert_close(verts, verts_ref, atol=1e-9, rtol=0)
        assert torch.equal(faces, faces_ref) and torch.equal(face_object, face_object_ref)
        assert torch.equal(urban[0].geometry.face_material, urban[1].geometry.face_material)

    def test_camera_pose_every_frame(self, urban):
        loaded, preset = urban
        for frame in range(preset.num_frames):
            torch.testing.assert_close(
                loaded.camera_pose(frame), preset.camera_pose(frame), atol=1e-12, rtol=0
            )


class TestCrateFile:
    @pytest.fixture(scope="class")
    @classmethod
    def scene(cls, tmp_path_factory):
        return load_scene(SCENES / "crate.toml")

    def test_mesh_from_obj(self, scene):
        crate = scene.objects[1].mesh
        assert crate.num_faces == 12 and bool((crate.face_material == Material.FACADE).all())
        assert float(crate.uv.min()) == 0.0 and float(crate.uv.max()) == 1.0
        tri = crate.verts[crate.faces]
        normal = torch.linalg.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        outward = tri.mean(1) - torch.tensor([0.0, 0.0, 0.5], dtype=torch.float64)
        assert bool(((normal * outward).sum(1) > 0).all()), "crate.obj faces must point outwards"

    def test_parts_placed(self, scene):
        stack = scene.objects[2].mesh
        assert stack.num_faces == 24
        top = stack.verts[stack.faces[12:].unique()]
        assert float(top[:, 2].min()) == pytest.approx(1.0) and float(top[:, 2].max()) == pytest.approx(1.6)
        assert float(top[:, 0].abs().max()) == pytest.approx(
            0.3 * (math.cos(math.radians(30)) + math.sin(math.radians(30)))
        )

    def test_static_camera_looks_along_x_pitched_down(self, scene):
        forward = scene.camera_pose(0)[:3, 2]  # camera z axis in the world
        expected = torch.tensor(
            [math.cos(math.radians(-8)), 0.0, math.sin(math.radians(-8))], dtype=torch.float64
        )
        torch.testing.assert_close(forward, expected, atol=1e-12, rtol=0)
        torch.testing.assert_close(
            scene.camera_pose(0)[:3, 3], torch.tensor([-6.0, 0.0, 1.6], dtype=torch.float64)
        )
        assert not scene.camera.trajectory.moving

    def test_relative_to_file_not_cwd(self, tmp_path, monkeypatch):
        monkeypatch.chdir(tmp_path)
        assert load_scene(SCENES / "crate.toml").objects[1].mesh.num_faces == 12


class TestKeyframes:
    def keyed(self, tmp_path, trajectory: str):
        text = with_object('kind = "box"\ncenter = [0.0, 0.0, 0.0]\nsize = [1.0, 1.0, 1.0]\n')
        text = text.replace("num_frames = 3", "num_frames = 21")
        return load_scene(write(tmp_path, text + "[objects.trajectory]\n" + trajectory, "keys.toml"))

    def test_halfway_position_and_rotation(self, tmp_path):
        scene = self.keyed(
            tmp_path,
            'type = "keyframes"\nframes = [0, 10]\npositions = [[0, 0, 0], [10, 2, 0]]\nyaw_deg = [0, 90]\n',
        )
        pose = scene.object_poses(5)[2]
        torch.testing.assert_close(pose[:3, 3], torch.tensor([5.0, 1.0, 0.0], dtype=torch.float64))
        torch.testing.assert_close(pose[:3, :3], transforms.rotation_zyx(45.0), atol=1e-12, rtol=0)
        fifth = scene.object_poses(2)[2]
        torch.testing.assert_close(fifth[:3, 3], torch.tensor([2.0, 0.4, 0.0], dtype=torch.float64))
        torch.testing.assert_close(fifth[:3, :3], transforms.rotation_zyx(18.0), atol=1e-12, rtol=0)
        torch.testing.assert_close(
            scene.object_poses(20)[2], scene.object_poses(10)[2]
        )  # held after the last key

    def test_slerp_of_a_general_rotation(self, tmp_path):
        scene = self.keyed(
            tmp_path,
            'type = "keyframes"\ntimes = [0.0, 0.5]\npositions = [[0, 0, 0], [0, 0, 0]]\n'
            "yaw_deg = [0, 90]\npitch_deg = 0\nroll_deg = [0, 90]\n",
        )
        end = transforms.rotation_zyx(90.0, 0.0, 90.0)
        half = scene.object_poses(6)[2][:3, :3]  # t = 0.25 s, halfway
        torch.testing.assert_close(
            half @ half, end, atol=1e-12, rtol=0
        )  # the geodesic midpoint from identity
        angle = math.acos((float(half.trace()) - 1) / 2)
        assert angle == pytest.approx(math.acos((float(end.trace()) - 1) / 2) / 2, abs=1e-12)


class TestGeometry:
    def test_base_scene(self, tmp_path):
        scene = load_scene(write(tmp_path, BASE, "ok.toml"))
        assert scene.name == "ok" and scene.fps == 24.0 and scene.lighting == Lighting()
        assert [o.mesh.num_faces for o in scene.objects] == [2, 12]
        torch.testing.assert_close(
            scene.object_poses(2)[1][:3, 3], torch.tensor([2 / 24, 0.0, 0.0], dtype=torch.float64)
        )

    def test_pixel_intrinsics(self, tmp_path):
        text = edited("focal_mm = 35.0\nsensor_width_mm = 36.0", "fx = 50.0\nfy = 40.0\ncy = 20.0")
        cam = load_scene(write(tmp_path, text)).intrinsics
        assert (cam.fx, cam.fy, cam.cx, cam.cy) == (50.0, 40.0, 32.0, 20.0)

    def test_glb_with_several_geometries(self, tmp_path):
        trimesh = pytest.importorskip("trimesh")
        group = trimesh.Scene()
        group.add_geometry(trimesh.creation.box(extents=(1.0, 1.0, 1.0)))
        group.add_geometry(
            trimesh.creation.box(extents=(1.0, 1.0, 1.0)),
            transform=trimesh.transformations.translation_matrix((0.0, 0.0, 5.0)),  # glTF +Z: torchflow +x
        )
        group.export(tmp_path / "two.glb")
        text = with_object(
            'mesh = "two.glb"\nmaterial = "glass"\n'
            "transform = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 2], [0, 0, 0, 1]]\n"
        )
        mesh = load_scene(write(tmp_path, text)).objects[2].mesh
        assert mesh.num_faces == 24 and bool((mesh.face_material == Material.GLASS).all())
        assert mesh.verts.min(0).values.tolist() == [-0.5, -0.5, 1.5] and mesh.verts.max(
            0
        ).values.tolist() == [5.5, 0.5, 2.5]

    def test_closed_mesh_files_are_solids(self, tmp_path):
        """A watertight, outward mesh piece is a solid, an open one is not, a mirrored placement drops it;
        a scene with such solids renders the same with and without them."""
        trimesh = pytest.importorskip("trimesh")
        group = trimesh.Scene()
        group.add_geometry(trimesh.creation.box(extents=(1.0, 1.0, 1.0)))
        open_box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
        open_box.update_faces(np.arange(len(open_box.faces)) >= 2)  # one side missing
        # in glTF's axes: its +X is torchflow's +y
        group.add_geometry(open_box, transform=trimesh.transformations.translation_matrix((3.0, 0.0, 0.0)))
        mirror = np.diag([-1.0, 1.0, 1.0, 1.0])
        mirror[:3, 3] = (-3.0, 0.0, 0.0)
        group.add_geometry(trimesh.creation.box(extents=(1.0, 1.0, 1.0)), transform=mirror)
        group.export(tmp_path / "three.glb")
        scene = load_scene(write(tmp_path, with_object('mesh = "three.glb"\n')))
        mesh = scene.objects[2].mesh
        piece_y = mesh.verts[mesh.faces].mean(1)[:, 1].round()  # 0: closed, 3: open, -3: mirrored
        assert mesh.face_solid[piece_y == 0].unique().tolist() == [0]
        assert mesh.face_solid[piece_y != 0].unique().tolist() == [-1]
        geometry, cams = scene.geometry, scene.camera_T_objects(0)
        verts = geometry.to_camera(cams).to(torch.float32)
        with_solids = rasterize(verts, geometry.faces, scene.intrinsics, face_solid=geometry.solids(cams))
        plain = rasterize(verts, geometry.faces, scene.intrinsics)
        assert torch.equal(with_solids.face_id, plain.face_id) and torch.equal(with_solids.depth, plain.depth)

    def test_tomli_missing_on_python_310(self, tmp_path, monkeypatch):
        monkeypatch.setattr(files, "tomllib", None)
        with pytest.raises(ImportError, match="tomli"):
            load_scene(write(tmp_path, BASE))


class TestTextMeshFiles:
    TRIANGLE = [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 3.0, 0.0]]
    FILES = {
        "cafe.obj": b"# caf\xe9 au lait\nv 0 0 0\nv 2 0 0\nv 0 3 0\nf 1 2 3\n",
        "cafe.off": b"OFF\n# caf\xe9 au lait\n3 1 0\n0 0 0\n2 0 0\n0 3 0\n3 0 1 2\n",
    }

    @pytest.mark.parametrize("name", FILES)
    def test_latin_1_comment_without_charset_normalizer(self, tmp_path, monkeypatch, name):
        # trimesh guesses the encoding of non-UTF-8 text with charset_normalizer, if that is installed
        monkeypatch.setitem(sys.modules, "charset_normalizer", None)
        (tmp_path / name).write_bytes(self.FILES[name])
        mesh = load_scene(write(tmp_path, with_object(f'mesh = "{name}"\n'))).objects[2].mesh
        assert mesh.verts.tolist() == self.TRIANGLE and mesh.faces.tolist() == [[0, 1, 2]]

    def test_utf_8_with_byte_order_mark(self, tmp_path):
        (tmp_path / "bom.obj").write_bytes("\ufeffv 0 0 0\nv 2 0 0\nv 0 3 0\n# café\nf 1 2 3\n".encode())
        mesh = load_scene(write(tmp_path, with_object('mesh = "bom.obj"\n'))).objects[2].mesh
        assert mesh.verts.tolist() == self.TRIANGLE


GARBAGE_PLY = (
    b"ply\nformat binary_little_endian 1.0\nelement vertex 100\nproperty float x\nend_header\n\x00\x01"
)

ERRORS = [
    ("truncated", BASE[: BASE.index("edge_v") + 12], "", "not a valid TOML file"),
    ("unknown key", edited("speed = 1.0", "sped = 1.0"), "camera.trajectory.sped", "did you mean 'speed'"),
    ("unknown top key", BASE + "\n[render]\nspp = 4\n", "render", "unknown key"),
    (
        "unknown object key",
        edited('name = "box"', 'name = "box"\ncolour = "red"'),
        "objects[1].colour",
        "unknown key",
    ),
    (
        "unknown part key",
        with_object(
            '[[objects.parts]]\nkind = "box"\ncenter = [0.0, 0.0, 0.5]\nsize = [1.0, 1.0, 1.0]\n'
            'materail = "kerb"\n'
        ),
        "objects[2].parts[0].materail",
        "did you mean 'material'",
    ),
    ("missing key", edited("num_frames = 3", ""), "scene.num_frames", "missing key; expected"),
    (
        "misspelt required key",
        edited("num_frames = 3", "num_frame = 3"),
        "scene.num_frames",
        "missing key ('num_frame' is given: did you mean 'num_frames'?)",
    ),
    (
        "misspelt required camera key",
        edited("width = 64", "widht = 64"),
        "camera.width",
        "missing key ('widht' is given: did you mean 'width'?)",
    ),
    ("zero width", edited("width = 64", "width = 0"), "camera.width", "an integer >= 1"),
    (
        "huge image",
        edited("width = 64\nheight = 48", "width = 100000\nheight = 100000"),
        "camera.width",
        "GiB of working memory",
    ),
    ("factor strength out of range", BASE + "\n[factors]\nfog = -0.1\n", "factors.fog", "fog must be"),
    ("unknown factor", BASE + "\n[factors]\nfgo = 0.1\n", "factors.fgo", "did you mean 'fog'"),
    ("factor field", BASE + "\n[factors.fog]\ndensty = 0.1\n", "factors.fog.densty", "'density'"),
    (
        "factor record value",
        BASE + "\n[factors.motion_blur]\nshutter = 2.0\n",
        "factors.motion_blur",
        "MotionBlur.shutter must be",
    ),
    (
        "record as a number",
        BASE + "\n[factors]\nmotion_blur = 0.5\n",
        "factors.motion_blur",
        "a table [factors.motion_blur] of MotionBlur's fields",
    ),
    (
        "strength as a table",
        BASE + "\n[factors.blur]\nshutter = 0.5\n",
        "factors.blur",
        "a number, the strength (MotionBlur.shutter",
    ),
    ("dusk and hour", BASE + "\n[factors]\ndusk = 0.5\nhour = 12.0\n", "factors.hour", "not both"),
    ("missing geometry", edited('kind = "box"', ""), "objects[1].kind", "missing key"),
    ("negative speed", edited("speed = 1.0", "speed = -2.0"), "camera.trajectory.speed", "m/s >= 0"),
    ("zero fps", edited("fps = 24.0", "fps = 0"), "scene.fps", "> 0"),
    (
        "vector length",
        edited("start = [0.0, 0.0, 0.0]", "start = [0.0, 0.0]"),
        "objects[1].trajectory.start",
        "3",
    ),
    ("wrong type", edited("id = 1", 'id = "one"'), "objects[1].id", "an integer"),
    ("bool as number", edited("width = 64", "width = true"), "camera.width", "an integer"),
    ("unknown kind", edited('kind = "box"', 'kind = "sphere"'), "objects[1].kind", '"vehicle"'),
    (
        "unknown type",
        edited('type = "constant_velocity"', 'type = "orbit"'),
        "objects[1].trajectory.type",
        '"keyframes"',
    ),
    (
        "unknown material",
        edited('kind = "box"', 'kind = "box"\nmaterial = "wood"'),
        "objects[1].material",
        '"facade"',
    ),
    ("duplicate id", edited("id = 1", "id = 0"), "objects[1].id", "not used by another object (objects[0])"),
    ("both intrinsics", edited("width = 64", "width = 64\nfx = 50.0"), "camera.focal_mm", "not both"),
    (
        "onboard object",
        edited('type = "constant_velocity"', 'type = "onboard"'),
        "objects[1].trajectory.type",
        "camera",
    ),
    ("nan", edited("fps = 24.0", "fps = nan"), "scene.fps", "finite"),
    (
        "key count",
        with_object(
            'kind = "box"\ncenter = [0, 0, 0]\nsize = [1, 1, 1]\n[objects.trajectory]\ntype = "keyframes"\n'
            "frames = [0, 1]\npositions = [[0, 0, 0]]\n"
        ),
        "objects[2].trajectory.positions",
        "2 arrays of 3",
    ),
    (
        "keys not increasing",
        with_object(
            'kind = "box"\ncenter = [0, 0, 0]\nsize = [1, 1, 1]\n[objects.trajectory]\ntype = "keyframes"\n'
            "frames = [1, 1]\npositions = [[0, 0, 0], [1, 0, 0]]\n"
        ),
        "objects[2].trajectory.frames",
        "strictly increasing",
    ),
    ("missing mesh", with_object('mesh = "nowhere.obj"\n'), "objects[2].mesh", "nowhere.obj"),
    ("corrupt mesh", with_object('mesh = "garbage.ply"\n'), "objects[2].mesh", "could not be read"),
    ("mesh without triangles", with_object('mesh = "empty.obj"\n'), "objects[2].mesh", "has none"),
    (
        "mirror scale",
        with_object('kind = "box"\ncenter = [0, 0, 0]\nsize = [1, 1, 1]\nscale = -1.0\n'),
        "objects[2].scale",
        "> 0",
    ),
    (
        "mirror transform",
        with_object(
            'kind = "box"\ncenter = [0, 0, 0]\nsize = [1, 1, 1]\n'
            "transform = [[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n"
        ),
        "objects[2].transform",
        "positive determinant",
    ),
]


class TestErrors:
    def test_missing_file(self, tmp_path):
        with pytest.raises(FileNotFoundError, match="absent.toml"):
            load_scene(tmp_path / "absent.toml")

    def test_a_folder_is_not_a_scene_file(self, tmp_path):
        with pytest.raises(ValueError, match=r"is a folder, not a scene file .*; it holds no \.toml file"):
            load_scene(tmp_path)
        with pytest.raises(
            ValueError,
            match=r"is a folder, not a scene file .*: crate\.toml, crossing\.toml, sky\.toml, street\.toml, "
            r"textured\.toml, urban\.toml$",
        ):
            load_scene(SCENES)

    def test_the_size_ceiling_is_a_rough_kib_a_pixel(self, tmp_path):
        assert files.BYTES_PER_PIXEL == 1024
        with pytest.raises(
            ValueError, match=r"camera\.width: .*100000x100000 \(H x W\) needs about 9536\.7 GiB"
        ):
            load_scene(write(tmp_path, edited("width = 64\nheight = 48", "width = 100000\nheight = 100000")))

    @pytest.mark.parametrize(
        ("text", "key_path", "expected"), [e[1:] for e in ERRORS], ids=[e[0] for e in ERRORS]
    )
    def test_message_names_file_and_key(self, tmp_path, text, key_path, expected):
        (tmp_path / "garbage.ply").write_bytes(GARBAGE_PLY)
        (tmp_path / "empty.obj").write_text("# nothing here\nv 0 0 0\n")
        with pytest.raises(ValueError) as info:
            load_scene(write(tmp_path, text))
        message = str(info.value)
        assert message.count("broken.toml") == 1 and f"{key_path}:" in message and expected in message, (
            message
        )


class TestTextureFiles:
    def write_scene(self, tmp_path, textures: str) -> Path:
        scene = (SCENES / "crate.toml").read_text()
        scene = scene.replace('"assets/crate.obj"', f'"{(SCENES / "assets" / "crate.obj").as_posix()}"')
        path = tmp_path / "textured.toml"
        path.write_text(scene + "\n" + textures)
        return path

    def test_texture_image_overrides_the_default(self, tmp_path):
        import numpy as np

        from torchflow.io.png import write_png
        from torchflow.render import mip_textures

        pixels = (np.arange(4 * 6 * 3).reshape(4, 6, 3) * 3).astype(np.uint8)
        write_png(tmp_path / "bricks.png", pixels)
        path = self.write_scene(tmp_path, '[textures.facade]\nimage = "bricks.png"\nmetres = [3.0, 2.0]\n')
        scene = load_scene(path)
        texture = scene.textures[int(Material.FACADE)]
        assert texture.metres == (3.0, 2.0)
        torch.testing.assert_close(
            texture.image, torch.tensor(pixels / 255.0, dtype=torch.float32).permute(2, 0, 1)
        )
        mips = mip_textures(scene.textures, "cpu")
        assert mips[int(Material.FACADE)].width == 6 and mips[int(Material.ROAD)].width > 6

    def test_lighting_table_and_road_texture(self, tmp_path):
        from torchflow.scene.textures import default_textures

        lighting = "[lighting]\nsun = 0.5\nambient = 0.25\nsky_horizon = [1.0, 0.5, 0.0]\n"
        path = self.write_scene(tmp_path, lighting)
        text = path.read_text().replace("[scene]\n", "[scene]\nroad_texture = 3\n")
        path.write_text(text)
        scene = load_scene(path)
        assert scene.lighting == Lighting(sun=0.5, ambient=0.25, sky_horizon=(1.0, 0.5, 0.0))
        road = int(Material.ROAD)
        assert scene.textures[road] is default_textures(3)[road]
        path.write_text(text.replace("sun = 0.5", "sun = -1.0"))
        with pytest.raises(ValueError, match=r"lighting\.sun"):
            load_scene(path)
        path.write_text(text.replace("road_texture = 3", "road_texture = 5"))
        with pytest.raises(ValueError, match=r"scene\.road_texture"):
            load_scene(path)

    def test_lighting_colour(self, tmp_path):
        scene = load_scene(self.write_scene(tmp_path, "[lighting]\ncolour = [1.0, 0.8, 0.6]\n"))
        assert scene.lighting == Lighting(colour=(1.0, 0.8, 0.6))

    def test_missing_image_and_unknown_material(self, tmp_path):
        path = self.write_scene(tmp_path, '[textures.facade]\nimage = "nope.png"\nmetres = [3.0, 2.0]\n')
        with pytest.raises(
            ValueError, match=r"textured\.toml: textures\.facade\.image: expected an existing PNG"
        ):
            load_scene(path)
        path = self.write_scene(tmp_path, '[textures.marble]\nimage = "nope.png"\nmetres = [3.0, 2.0]\n')
        with pytest.raises(ValueError, match=r"textures\.marble: unknown material"):
            load_scene(path)


class TestFactors:
    """[factors]: the strengths of presets.apply_strengths by name, and the factor records by table."""

    def test_strengths_as_apply_strengths_sets_them(self, tmp_path):
        from torchflow.scene.presets import apply_strengths

        text = BASE + "\n[factors]\nfog = 0.02\nblur = 0.5\nnoise = 0.01\nexposure = -0.5\nspecular = 0.3\n"
        text += "wet = 0.7\nshadows = 0.8\ndusk = 0.5\n"
        scene = load_scene(write(tmp_path, text, "factors.toml"))
        plain = load_scene(write(tmp_path, BASE, "plain.toml"))
        strengths = dict(fog=0.02, blur=0.5, noise=0.01, exposure=-0.5, specular=0.3, wet=0.7, shadows=0.8)
        expected = apply_strengths(plain, {**strengths, "dusk": 0.5})
        assert scene.factors == expected.factors and scene.lighting == expected.lighting
        assert scene.factors.on == ("motion_blur", "fog", "materials", "shadows", "light_change", "sensor")

    def test_hour(self, tmp_path):
        scene = load_scene(write(tmp_path, BASE + "\n[factors]\nhour = 19.0\n", "hour.toml"))
        assert scene.lighting == Lighting.at(19.0)

    def test_every_record_and_field(self, tmp_path):
        from torchflow.scene.factors import Fog, LightChange, Materials, MotionBlur, Sensor, Shadows

        text = (
            BASE
            + """
[factors.motion_blur]
shutter = 0.5
max_step_px = 2.0
max_samples = 8

[factors.fog]
density = 0.03
airlight = [0.7, 0.75, 0.8]
height_falloff = 20.0

[factors.materials]
specular = 0.4
shininess = 32.0
wet_road = 0.2

[factors.shadows]
enabled = true
resolution = 512
darkness = 0.3

[factors.light_change]
exposure_per_frame = 0.25

[factors.sensor]
shot = 0.001
read = 0.01
gain = 1.5
vignetting = 0.2
gamma = 2.2
seed = 7
"""
        )
        f = load_scene(write(tmp_path, text, "records.toml")).factors
        assert f.motion_blur == MotionBlur(0.5, 2.0, 8)
        assert f.fog == Fog(0.03, (0.7, 0.75, 0.8), 20.0)
        assert f.materials == Materials(0.4, 32.0, 0.2)
        assert f.shadows == Shadows(True, 512, 0.3)
        assert f.light_change == LightChange(0.25)
        assert f.sensor == Sensor(0.001, 0.01, 1.5, 0.2, 2.2, 7)

    def test_a_strength_over_its_record(self, tmp_path):
        text = BASE + "\n[factors]\nblur = 0.25\n\n[factors.motion_blur]\nshutter = 0.5\nmax_samples = 4\n"
        blur = load_scene(write(tmp_path, text, "both.toml")).factors.motion_blur
        assert (blur.shutter, blur.max_samples) == (0.25, 4)

    def test_every_strength_and_record_is_a_key(self):
        """Every factor of the Python API reaches scene files: the strengths and the records' fields."""
        import dataclasses

        from torchflow.scene.factors import Factors
        from torchflow.scene.presets import FACTOR_STRENGTHS

        readme = (SCENES / "README.md").read_text()
        for name in FACTOR_STRENGTHS:
            assert f"| `{name}` |" in readme, name
        for record in dataclasses.fields(Factors):
            assert f"`[factors.{record.name}]`" in readme, record.name
            for field in dataclasses.fields(type(getattr(Factors(), record.name))):
                assert f"`{field.name}`" in readme, (record.name, field.name)


class TestEveryKeyIsDocumented:
    def test_every_key_the_loader_reads_is_in_the_readme(self, tmp_path, monkeypatch):
        """Load files that reach every branch of the loader, record every key it asks for, and find each
        in scenes/README.md (in backticks)."""
        import re

        from torchflow.io.png import write_png
        from torchflow.scene.loading import schema

        asked = set()
        for accessor in ("has", "raw"):
            original = getattr(schema.Table, accessor)

            def recording(self, key, *args, _original=original, **kwargs):
                asked.add(key)
                return _original(self, key, *args, **kwargs)

            monkeypatch.setattr(schema.Table, accessor, recording)
        write_png(tmp_path / "bricks.png", np.zeros((4, 4, 3), np.uint8))
        (tmp_path / "assets").mkdir()
        (tmp_path / "assets" / "crate.obj").write_bytes((SCENES / "assets" / "crate.obj").read_bytes())
        extra = """
[lighting]
sun = 0.5

[textures.facade]
image = "bricks.png"
metres = [3.0, 2.0]

[factors]
blur = 0.1
hour = 12.0
""" + "".join(f"\n[factors.{name}]\n" for name in ("motion_blur", "fog", "materials", "shadows",
                                                    "light_change", "sensor"))  # fmt: skip
        pixels = edited("focal_mm = 35.0\nsensor_width_mm = 36.0", "fx = 50.0\nfy = 50.0\nbaseline = 0.5")
        keyframes = with_object(
            'kind = "prism"\ncenter = [0, 0, 0]\nradius = 1.0\nwidth = 1.0\n'
            "transform = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n"
            '[objects.trajectory]\ntype = "keyframes"\ntimes = [0, 1]\npositions = [[0, 0, 0], [1, 0, 0]]\n'
        )
        vehicle = with_object('kind = "vehicle"\n[objects.trajectory]\ntype = "static"\n')
        for k, text in enumerate((BASE + extra, pixels, keyframes, vehicle)):
            load_scene(write(tmp_path, text, f"scene{k}.toml"))
        for path in (SCENES / "urban.toml", SCENES / "crate.toml"):
            load_scene(path)
        readme = re.sub(r"```.*?```", "", (SCENES / "README.md").read_text(), flags=re.S)  # the prose
        documented = {
            word for quoted in re.findall(r"`([^`]+)`", readme) for word in re.findall(r"\w+", quoted)
        }
        assert len(asked) > 80
        assert sorted(asked - documented) == []
