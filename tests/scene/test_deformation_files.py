"""Deformation in scene files: `vertex_animation = "file.npz"` and a glTF / GLB mesh's skin playing an
`animation` on the scene clock, placed as the mesh is; every bad key names the file and the key."""

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from torchflow.errors import UserError
from torchflow.scene import load_scene, transforms
from torchflow.scene.loading.deformation_files import load_vertex_animation
from torchflow.scene.loading.gltf_skins import load_rig
from torchflow.scene.loading.mesh_files import load_mesh

ASSETS = Path(__file__).resolve().parents[2] / "scenes" / "assets"

BASE = """
[scene]
fps = 10.0
num_frames = 16

[camera]
width = 64
height = 48
fx = 50.0
fy = 50.0

[camera.trajectory]
type = "static"
position = [-6.0, 0.0, 1.0]

[[objects]]
name = "ground"
id = 0
kind = "grid"
corner = [-5.0, -5.0, 0.0]
edge_u = [10.0, 0.0, 0.0]
edge_v = [0.0, 10.0, 0.0]
"""


def scene_with(tmp_path: Path, keys: str, name: str = "walk.toml"):
    shutil.copy(ASSETS / "walker.glb", tmp_path / "walker.glb")
    text = BASE + f'\n[[objects]]\nname = "person"\nid = 1\n{keys}\n'
    (tmp_path / name).write_text(text)
    return tmp_path / name


def person_verts(scene, frame) -> torch.Tensor:
    """The world vertices of the second object (after the ground's)."""
    return scene.world_triangles(frame)[0][scene.objects[0].mesh.verts.shape[0] :]


def test_a_walker_walks_on_the_scene_clock(tmp_path):
    keys = (
        'mesh = "walker.glb"\nanimation = "walk"\nanimation_speed = 2.0\nanimation_offset_s = 0.1\n'
        "rotation_deg = [90.0, 0.0, 0.0]\ntranslation = [0.0, 0.0, 0.5]\n"
        '[objects.trajectory]\ntype = "constant_velocity"\n'
        "start = [1.0, 0.0, 0.0]\nvelocity = [0.0, 1.0, 0.0]\n"
    )
    scene = load_scene(scene_with(tmp_path, keys))
    assert scene.deforming
    rest = load_mesh(tmp_path / "walker.glb").mesh.verts
    unplaced = load_rig(tmp_path / "walker.glb").skin("walk")
    place = transforms.rigid(transforms.rotation_zyx(90.0, 0.0, 0.0), (0.0, 0.0, 0.5))
    for frame in (0, 3, 7.5):
        t = frame / 10.0
        moved = unplaced.verts(t * 2.0 + 0.1, rest)  # glTF time = scene time * speed + offset
        expected = moved @ place[:3, :3].T + place[:3, 3] + torch.tensor([1.0, t, 0.0], dtype=torch.float64)
        torch.testing.assert_close(person_verts(scene, frame), expected)
    assert torch.equal(scene.world_triangles(0)[1], scene.world_triangles(5)[1])


def test_the_first_animation_plays_by_default_and_loops(tmp_path):
    scene = load_scene(scene_with(tmp_path, 'mesh = "walker.glb"'))
    torch.testing.assert_close(person_verts(scene, 2), person_verts(scene, 12))  # the 1 s walk cycle
    held = load_scene(scene_with(tmp_path, 'mesh = "walker.glb"\nanimation_loop = false', "held.toml"))
    torch.testing.assert_close(person_verts(held, 10), person_verts(held, 14))
    assert not torch.allclose(person_verts(held, 2), person_verts(held, 12))
    stand = load_scene(scene_with(tmp_path, 'mesh = "walker.glb"\nanimation = "stand"', "stand.toml"))
    rest = load_mesh(tmp_path / "walker.glb").mesh.verts
    torch.testing.assert_close(person_verts(stand, 4), rest, atol=1e-6, rtol=0)


def test_vertex_animation_file(tmp_path):
    keys = torch.zeros((2, 24, 3), dtype=torch.float64)
    keys[1] += 1.0
    np.savez(tmp_path / "box.npz", times=np.array([0.0, 1.0]), verts=keys.numpy())
    path = scene_with(tmp_path, 'kind = "box"\ncenter = [0.0, 0.0, 0.5]\nsize = [1.0, 1.0, 1.0]\n'
                                'vertex_animation = "box.npz"')  # fmt: skip
    scene = load_scene(path)
    torch.testing.assert_close(person_verts(scene, 5), torch.full((24, 3), 0.5, dtype=torch.float64))
    animation = load_vertex_animation(tmp_path / "box.npz")
    assert torch.equal(animation.times, torch.tensor([0.0, 1.0], dtype=torch.float64))


def npz(tmp_path, **arrays):
    np.savez(tmp_path / "anim.npz", **arrays)
    return 'kind = "box"\ncenter = [0.0, 0.0, 0.5]\nsize = [1.0, 1.0, 1.0]\nvertex_animation = "anim.npz"'


@pytest.mark.parametrize(
    "arrays, match",
    [
        (
            dict(times=[0.0, 1.0], verts=np.zeros((2, 5, 3))),
            r"'anim.npz': the vertex animation has 5 vertices .* 24",
        ),
        (dict(times=[0.0, 1.0]), r"anim.npz': no array 'verts'"),
        (
            dict(times=[1.0, 1.0], verts=np.zeros((2, 24, 3))),
            r"'times' must be finite and strictly increasing",
        ),
        (
            dict(times=[0.0, 1.0], verts=np.full((2, 24, 3), np.nan)),
            r"'verts' has NaN or Inf \(key 0, vertex 0\)",
        ),
        (dict(times=[0.0], verts=np.zeros((2, 24, 3))), r"'verts' must have shape \(K, V, 3\) with K = 1"),
    ],
)
def test_bad_vertex_animations(tmp_path, arrays, match):
    path = scene_with(tmp_path, npz(tmp_path, **arrays))
    with pytest.raises(UserError, match=r"walk.toml: objects\[1\].vertex_animation: .*" + match):
        load_scene(path)


BOX = 'kind = "box"\ncenter = [0.0, 0.0, 0.5]\nsize = [1.0, 1.0, 1.0]\n'
WALKER = 'mesh = "walker.glb"\n'


@pytest.mark.parametrize(
    "keys, match",
    [
        (WALKER + 'animation = "run"', r"animation: .*no animation 'run'; its animations: 'walk', 'stand'"),
        (BOX + 'animation = "walk"', r"animation: expected a glTF / GLB mesh with a skin or animations"),
        (WALKER + 'animation_speed = "fast"', r"animation_speed: expected a finite number"),
        (WALKER + "animation_loop = 1", r"animation_loop: expected true or false"),
        (WALKER + 'vertex_animation = "anim.npz"', r"vertex_animation: .*not both"),
        (
            BOX + 'vertex_animation = "none.npz"',
            r"vertex_animation: vertex animation file .*none.npz' not found",
        ),
        (WALKER + 'animaton = "walk"', r"animaton: unknown key \(did you mean 'animation'"),
    ],
)
def test_bad_animation_keys(tmp_path, keys, match):
    with pytest.raises(UserError, match=r"walk.toml: objects\[1\]." + match):
        load_scene(scene_with(tmp_path, keys))


def test_the_docs_example_runs_and_prints_what_it_says(monkeypatch):
    """docs/skins.md's Python block, run from the repository root, prints what its comments say."""
    import contextlib
    import io
    import re

    root = ASSETS.parents[1]
    block = re.findall(r"^```python\n(.*?)^```", (root / "docs" / "skins.md").read_text(), re.M | re.S)[0]
    expected = [m.group(1) for line in block.splitlines() if (m := re.match(r"^print\(.*\)  # (.*)$", line))]
    monkeypatch.chdir(root)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(block, "docs/skins.md", "exec"), {"__name__": "__main__"})
    assert out.getvalue().splitlines() == expected


def test_the_readme_example_loads(tmp_path):
    """scenes/README.md's deformation example, as an object of a scene next to scenes/assets."""
    readme = (ASSETS.parent / "README.md").read_text()
    section = readme[readme.index("### Deformation") :]
    example = section[section.index("```toml\n") + 8 : section.index("```\n", section.index("```toml"))]
    path = tmp_path / "example.toml"
    path.write_text(BASE + example.replace('"assets/walker.glb"', f'"{ASSETS / "walker.glb"}"'))
    scene = load_scene(path)
    person = scene.objects[1]
    assert person.deformation is not None and person.deformation.speed == 1.2
    lowest = min(float(person_verts(scene, f)[:, 2].min()) for f in range(0, 10, 3))
    assert 0.14 < lowest < 0.17  # on the sidewalk, 0.15 m up
