"""glTF skins from files: hand-built fixtures (written here, as .glb, .gltf + data URI and .gltf + .bin)
checked against the reference of test_skinning on the fixture's own numbers, the vertex order of the
rendered mesh, the axis conversion, the committed walker, and every bad input."""

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.scene.gltf_writer import Buffer, write
from tests.scene.test_skinning import ref_globals, ref_lbs, ref_matrix, ref_sample
from torchflow.errors import UserError
from torchflow.scene import load_scene
from torchflow.scene.loading.gltf_skins import load_rig, matrix_trs
from torchflow.scene.loading.mesh_files import load_mesh

ASSETS = Path(__file__).resolve().parents[2] / "scenes" / "assets"
# torchflow (x, y, z) = glTF (z, x, y), written out here apart from the library's WORLD_T_GLTF
AXES = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def f32(values):
    return np.asarray(values, np.float32).astype(np.float64)


def about(axis, degrees):
    half = math.radians(degrees) / 2
    return f32([*(math.sin(half) * np.asarray(axis, float)), math.cos(half)])


# --- the fixture: a ladder of quads along glTF +Y on two joints, a rigid triangle on the second ----
ROWS = [0.0, 0.5, 1.0, 1.5, 2.0]
POSITIONS = f32([(x, y, 0.1 * y * y) for y in ROWS for x in (-0.1, 0.1)])
FACES = np.array(
    [f for r in range(4) for f in ((2 * r, 2 * r + 1, 2 * r + 3), (2 * r, 2 * r + 3, 2 * r + 2))]
)
ROW_WEIGHTS = [(255, 0), (255, 0), (128, 127), (64, 191), (0, 255)]  # normalized bytes: root, elbow
HAT = f32([(0.0, 0.0, 0.0), (0.2, 0.0, 0.0), (0.0, 0.3, 0.0)])
REST = {  # node: (translation, rotation, scale), glTF's
    0: (f32([0.0, 0.2, 0.0]), about((0, 0, 1), 10.0), f32([1.0, 1.0, 1.0])),
    1: (f32([0.0, 1.0, 0.0]), about((1, 0, 0), -20.0), f32([1.0, 1.0, 1.0])),
    2: (f32([5.0, 0.0, 0.0]), about((0, 1, 0), 30.0), f32([1.0, 1.0, 1.0])),  # ignored: a skinned node
    3: (f32([0.0, 0.8, 0.1]), about((0, 1, 0), 45.0), f32([1.0, 2.0, 1.0])),
}
PARENTS = [-1, 0, -1, 1]
TIMES = f32([0.0, 0.5, 1.0, 2.0])
ELBOW_ROTATION = np.stack([about((0, 0, 1), a) for a in (0.0, 60.0, 100.0, -30.0)])
ROOT_TRANSLATION = f32([(0, 0.2, 0), (0.3, 0.2, 0), (0.3, 0.5, 0), (0, 0.2, 0.4)])
ELBOW_SCALE = f32(np.random.default_rng(0).uniform(0.5, 1.5, size=(4, 3, 3)))  # in-tangent, value, out


def inverse_binds() -> np.ndarray:
    locals_ = [ref_matrix(*REST[j]) for j in (0, 1)]
    return f32(np.stack([np.linalg.inv(g) for g in ref_globals([-1, 0], locals_)]))


def fixture(path: Path, kind="glb", *, change=None, attributes=None, **animation_options) -> Path:
    """Write the fixture; `change(header, buffer)` may spoil it, `attributes` replace the skinned ones."""
    buffer = Buffer()
    joints = np.array([(0, 1, 0, 0) for _ in ROWS for _ in (0, 1)], np.uint16)
    position, joint = buffer.interleaved([POSITIONS, joints], ["<f4", "<u2"])
    weights = np.array([(a, b, 0, 0) for a, b in ROW_WEIGHTS for _ in (0, 1)], np.uint8)
    skinned = {
        "POSITION": position,
        "JOINTS_0": joint,
        "WEIGHTS_0": buffer.add(weights, "<u1", normalized=True),
        **(attributes(buffer) if attributes else {}),
    }
    hat = {"POSITION": buffer.add(HAT)}
    nodes = []
    for j in range(4):
        t, r, s = REST[j]
        nodes.append(
            {"name": f"node{j}", "translation": t.tolist(), "rotation": r.tolist(), "scale": s.tolist()}
        )
    nodes[0]["children"], nodes[1]["children"] = [1], [3]
    nodes[2].update(mesh=0, skin=0)
    nodes[3]["mesh"] = 1
    times = buffer.add(TIMES)
    samplers = [
        {"input": times, "output": buffer.add(ELBOW_ROTATION), **animation_options},
        {"input": times, "output": buffer.add(ROOT_TRANSLATION), "interpolation": "STEP"},
        {"input": times, "output": buffer.add(ELBOW_SCALE.reshape(-1, 3)), "interpolation": "CUBICSPLINE"},
    ]
    channels = [
        {"sampler": 0, "target": {"node": 1, "path": "rotation"}},
        {"sampler": 1, "target": {"node": 0, "path": "translation"}},
        {"sampler": 2, "target": {"node": 1, "path": "scale"}},
    ]
    wave = buffer.add(np.stack([about((0, 1, 0), 0.0), about((0, 1, 0), 90.0)]))
    header = {
        "scene": 0,
        "scenes": [{"nodes": [0, 2]}],
        "nodes": nodes,
        "meshes": [
            {"primitives": [{"attributes": skinned, "indices": buffer.add(FACES.reshape(-1), "<u2")}]},
            {"primitives": [{"attributes": hat}]},
        ],
        "skins": [{"joints": [0, 1], "inverseBindMatrices": buffer.add(inverse_binds().transpose(0, 2, 1).reshape(-1, 16))}],  # noqa: E501
        "animations": [
            {"name": "bend", "samplers": samplers, "channels": channels},
            {"name": "wave", "samplers": [{"input": buffer.add(f32([0.0, 1.0])), "output": wave}],
             "channels": [{"sampler": 0, "target": {"node": 0, "path": "rotation"}}]},
        ],
    }  # fmt: skip
    if change is not None:
        change(header, buffer)
    return write(path / ("arm.glb" if kind == "glb" else "arm.gltf"), header, buffer, kind)


def reference(s: float) -> np.ndarray:
    """torchflow-axes vertices of the skinned ladder then the hat at skin time s (the "bend" animation)."""
    trs = {j: [v.copy() for v in REST[j]] for j in REST}
    trs[1][1] = ref_sample("LINEAR", TIMES, ELBOW_ROTATION, s, True)
    trs[0][0] = ref_sample("STEP", TIMES, ROOT_TRANSLATION, s, False)
    trs[1][2] = ref_sample("CUBICSPLINE", TIMES, ELBOW_SCALE, s, False)
    globals_ = ref_globals(PARENTS, [ref_matrix(*trs[j]) for j in range(4)])
    joints = [(0, 1, 0, 0)] * len(POSITIONS)
    weights = [(a / 255, b / 255, 0, 0) for a, b in ROW_WEIGHTS for _ in (0, 1)]
    ladder = ref_lbs(globals_[:2], inverse_binds(), joints, weights, POSITIONS)  # node 2's transform ignored
    hat = (globals_[3] @ np.c_[HAT, np.ones(3)].T).T[:, :3]
    return np.concatenate([ladder, hat]) @ AXES.T


@pytest.mark.parametrize("kind", ["glb", "data", "bin"])
def test_a_skinned_file_deforms_as_the_reference(tmp_path, kind):
    file = fixture(tmp_path, kind)
    mesh = load_mesh(file).mesh
    rig = load_rig(file)
    assert list(rig.animations) == ["bend", "wave"]
    skin = rig.skin(loop=False)
    for s in (0.0, 0.25, 0.5, 0.7, 1.5, 2.0, 3.0):
        np.testing.assert_allclose(skin.verts(s, mesh.verts).numpy(), reference(s), atol=1e-6)


def test_vertex_order_is_the_accessors(tmp_path):
    """The mesh torchflow renders has the file's vertices in the accessors' order (here the skinned
    primitive, placed by its node, then the triangle), so JOINTS_0 / WEIGHTS_0 line up with it."""
    mesh = load_mesh(fixture(tmp_path)).mesh
    node2 = ref_matrix(*REST[2])
    ladder = (np.c_[POSITIONS, np.ones(len(POSITIONS))] @ node2.T)[:, :3] @ AXES.T
    np.testing.assert_allclose(mesh.verts[: len(POSITIONS)].numpy(), ladder, atol=1e-6)
    assert torch.equal(mesh.faces[: len(FACES)], torch.from_numpy(FACES))
    rig = load_rig(tmp_path / "arm.glb")
    assert rig.joints.shape == (len(POSITIONS) + len(HAT), 4) == (mesh.verts.shape[0], 4)


def test_speed_offset_and_loop(tmp_path):
    file = fixture(tmp_path)
    mesh, rig = load_mesh(file).mesh, load_rig(file)
    skin = rig.skin("bend", speed=0.5, offset_s=0.25)
    np.testing.assert_allclose(skin.verts(1.0, mesh.verts).numpy(), reference(0.75), atol=1e-6)
    np.testing.assert_allclose(skin.verts(4.5, mesh.verts).numpy(), reference(0.5), atol=1e-6)  # 2.5 mod 2
    wave = rig.skin("wave")
    assert wave.duration == 1.0
    assert not torch.allclose(wave.verts(0.5, mesh.verts), skin.verts(0.5, mesh.verts))


def test_rigid_geometry_under_a_joint_is_rigid(tmp_path):
    file = fixture(tmp_path)
    mesh, skin = load_mesh(file).mesh, load_rig(file).skin("wave")
    rigid = skin.face_rigid(mesh.faces)
    assert rigid.tolist() == [True, True, False, False, False, False, False, False, True]


def test_gltf_front_faces_torchflow_forward():
    """A glTF asset's front (+Z) ends up along +x, its up (+Y) along +z, its left (+X) along +y: the
    walker's nose and toes are its foremost points, its head the top, its left hand on +y."""
    walker = load_mesh(ASSETS / "walker.glb").mesh
    verts = walker.verts
    top, front = int(verts[:, 2].argmax()), verts[:, 0] > 0.1
    assert 1.7 < float(verts[top, 2]) < 1.8 and abs(float(verts[top, 0])) < 0.05
    assert bool((verts[front, 2] < 0.1).any()) and bool((verts[front, 2] > 1.6).any())  # toes and nose
    assert float(verts[:, 0].min()) > -0.12  # nothing sticks out behind
    rig = load_rig(ASSETS / "walker.glb")
    on_left_hand = rig.parents[rig.joints[:, 0]] == 7  # the walker's node 7 is hand.L
    assert bool(on_left_hand.any()) and bool((verts[on_left_hand, 1] > 0.15).all())


def test_matrix_nodes_decompose():
    rotation = ref_matrix(f32([1.0, 2.0, 3.0]), about((1, 1, 0) / np.sqrt(2), 70.0), f32([0.5, 2.0, 1.5]))
    t, q, s = matrix_trs(rotation)
    np.testing.assert_allclose(ref_matrix(t, q, s), rotation, atol=1e-12)


def test_walker_loads_walks_and_loops():
    file = ASSETS / "walker.glb"
    asset, rig = load_mesh(file), load_rig(file)
    assert list(rig.animations) == ["walk", "stand"]
    assert asset.material_names == ("skin", "shirt", "trousers", "shoes")
    skin = rig.skin()
    rest = asset.mesh.verts
    assert skin.duration == 1.0
    torch.testing.assert_close(skin.verts(0.2, rest), skin.verts(1.2, rest))
    feet = rig.parents[rig.joints[:, 0]]
    left, right = feet == 10, feet == 16  # foot.L, foot.R
    step = skin.verts(0.0, rest)  # the left heel strikes: the left leg forward
    assert float(step[left, 0].mean()) > float(step[right, 0].mean()) + 0.3
    lowest = min(float(skin.verts(t, rest)[:, 2].min()) for t in np.linspace(0.0, 1.0, 41))
    assert -1e-6 < lowest < 1e-6  # a foot on the ground, never below it (float32 keys: ~3e-8 m)
    torch.testing.assert_close(rig.skin("stand").verts(0.7, rest), rest, atol=1e-6, rtol=0)


def make_walker():
    spec = importlib.util.spec_from_file_location("make_walker", ASSETS / "make_walker.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_crossing_walker_keeps_its_stance_foot_still(tmp_path):
    """The walker of scenes/crossing.toml, alone in a copy of that file: its trajectory speed is the
    walk's stride per cycle times the animation speed, and at each stance phase its planted foot stands
    on the sidewalk (z = 0.15; within 0.1 mm between keys) with a world velocity under 2 % of the walking
    speed; in mid-swing it comes forward faster than the body."""
    header, *blocks = (ASSETS.parent / "crossing.toml").read_text().split("[[objects]]")
    (block,) = (b for b in blocks if 'name = "walker-glb"' in b)
    block = block.replace('"assets/walker.glb"', json.dumps(str(ASSETS / "walker.glb")))
    (tmp_path / "walker.toml").write_text(header + "[[objects]]" + block)
    scene = load_scene(tmp_path / "walker.toml")
    (walker,) = scene.objects
    maker = make_walker()
    speed = maker.STRIDE_M / maker.CYCLE_S * walker.deformation.speed
    assert math.hypot(*walker.trajectory.velocity) == pytest.approx(speed, rel=1e-9)
    rig = load_rig(ASSETS / "walker.glb")
    foot = rig.parents[rig.joints[:, 0]] == 10  # foot.L, on the ground for cycle phases [0, DUTY)
    dt = 1e-3
    for phase in (0.02, 0.15, 0.3, 0.45, 0.58):
        frame = phase * maker.CYCLE_S / walker.deformation.speed * scene.fps
        here = scene.world_triangles(frame)[0][foot]
        there = scene.world_triangles(frame + dt * scene.fps)[0][foot]
        assert float((there - here).norm(dim=1).max()) / dt < 0.02 * speed
        assert 0.15 - 1e-6 < float(here[:, 2].min()) < 0.15 + 1e-4  # on the ground, not below it
    frame = (1 + maker.DUTY) / 2 * maker.CYCLE_S / walker.deformation.speed * scene.fps  # mid-swing
    swing = scene.world_triangles(frame + dt * scene.fps)[0][foot] - scene.world_triangles(frame)[0][foot]
    assert float(swing.mean(0).norm()) / dt > 1.5 * speed


def test_walker_glb_is_what_its_script_writes():
    data = make_walker().walker()
    assert data == (ASSETS / "walker.glb").read_bytes() and len(data) < 200_000


# --- bad files ------------------------------------------------------------------------------------
def joints_out_of_range(header, buffer):
    prim = header["meshes"][0]["primitives"][0]["attributes"]
    prim["JOINTS_0"] = buffer.add(np.array([(0, 2, 0, 0)] * len(POSITIONS)), "<u1")


def no_weights(header, buffer):
    del header["meshes"][0]["primitives"][0]["attributes"]["WEIGHTS_0"]


def weights(values):
    def change(header, buffer):
        prim = header["meshes"][0]["primitives"][0]["attributes"]
        prim["WEIGHTS_0"] = buffer.add(np.tile(values, (len(POSITIONS), 1)))

    return change


def times_not_increasing(header, buffer):
    header["animations"][0]["samplers"][0]["input"] = buffer.add(f32([0.0, 1.0, 1.0, 2.0]))


def morph_weights(header, buffer):
    header["animations"][1]["channels"][0]["target"]["path"] = "weights"


def sparse(header, buffer):
    header_accessor = buffer.accessors[header["skins"][0]["inverseBindMatrices"]]
    header_accessor["sparse"] = {"count": 1}


def eight_influences(header, buffer):
    header["meshes"][0]["primitives"][0]["attributes"]["JOINTS_1"] = 0


def strip(header, buffer):
    header["meshes"][0]["primitives"][0]["mode"] = 5


@pytest.mark.parametrize(
    "change, match",
    [
        (
            joints_out_of_range,
            r"arm.glb.*attributes.JOINTS_0: vertex 0 names joint 2, out of range: the skin has 2",
        ),
        (no_weights, r"arm.glb.*primitives\[0\].attributes: a skinned mesh without WEIGHTS_0"),
        (weights([0.0, 0.0, 0.0, 0.0]), r"WEIGHTS_0: vertex 0 has weights that are all 0"),
        (weights([np.nan, 0.0, 0.0, 0.0]), r"WEIGHTS_0: weights must be finite and >= 0"),
        (weights([-0.5, 1.5, 0.0, 0.0]), r"WEIGHTS_0: weights must be finite and >= 0"),
        (times_not_increasing, r"animations\[0\].samplers\[0\].input.*strictly increasing"),
        (morph_weights, r"animations\[1\].channels\[0\].target.path: animates 'weights'"),
        (sparse, r"skins\[0\].inverseBindMatrices .*sparse accessors are not read"),
        (eight_influences, r"JOINTS_1: more than 4 influences"),
        (strip, r"another vertex order than the file's accessors"),
    ],
)
def test_bad_files_are_refused(tmp_path, change, match):
    file = fixture(tmp_path, change=change)
    with pytest.raises(UserError, match=match):
        load_rig(file)


def test_weights_not_summing_to_one_are_normalised_with_a_warning(tmp_path):
    file = fixture(tmp_path, change=weights([0.5, 0.25, 0.0, 0.0]))
    with pytest.warns(
        UserWarning, match=r"arm.glb.*WEIGHTS_0: the weights of 10 of 10 vertices do not sum to 1"
    ):
        rig = load_rig(file)
    torch.testing.assert_close(rig.weights[:10, :2], torch.tensor([[2 / 3, 1 / 3]] * 10, dtype=torch.float64))


def test_unknown_animation_lists_the_files(tmp_path):
    rig = load_rig(fixture(tmp_path))
    with pytest.raises(UserError, match=r"arm.glb.*no animation 'run'; its animations: 'bend', 'wave'"):
        rig.skin("run")


def test_missing_buffer_file(tmp_path):
    file = fixture(tmp_path, "bin")
    file.with_suffix(".bin").unlink()
    with pytest.raises(FileNotFoundError, match=r"arm.gltf.*buffers\[0\].uri .*arm.bin.* not found"):
        load_rig(file)


def test_a_file_without_skins_or_animations_has_no_rig(tmp_path):
    assert load_rig(ASSETS / "textured.glb") is None
