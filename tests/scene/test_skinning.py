"""Skins against a reference written here from glTF 2.0's definitions: the joint hierarchy from TRS,
linear blend skinning vertex by vertex, slerp through the relative rotation, glTF's Hermite spline."""

import math

import numpy as np
import pytest
import torch

from torchflow.camera import Intrinsics
from torchflow.errors import UserError
from torchflow.scene import Scene, SceneObject
from torchflow.scene.primitives import box
from torchflow.scene.scene import CameraRig
from torchflow.scene.skinning import Channel, Skin
from torchflow.scene.trajectory import Static

CAM = Intrinsics(fx=50.0, fy=50.0, cx=32.0, cy=24.0, width=64, height=48)


# --- the reference ----------------------------------------------------------------------------------
def qmul(a, b):
    """Hamilton product of quaternions (x, y, z, w)."""
    av, aw, bv, bw = np.asarray(a[:3]), a[3], np.asarray(b[:3]), b[3]
    return np.append(aw * bv + bw * av + np.cross(av, bv), aw * bw - av @ bv)


def qrotate(q, v):
    """v rotated by the unit quaternion q: q (v, 0) q*."""
    q = np.asarray(q) / np.linalg.norm(q)
    return qmul(qmul(q, np.append(v, 0.0)), q * [-1, -1, -1, 1])[:3]


def ref_slerp(q0, q1, u):
    """q0 (q0* q1)^u along the shorter arc."""
    rel = qmul(np.asarray(q0) * [-1, -1, -1, 1], q1)
    if rel[3] < 0:
        rel = -rel
    half = math.acos(min(1.0, rel[3]))
    if half < 1e-12:
        return np.asarray(q0, dtype=float)
    axis = rel[:3] / math.sin(half)
    return qmul(q0, np.append(axis * math.sin(u * half), math.cos(u * half)))


def ref_hermite(t0, t1, v0, b0, v1, a1, t):
    """glTF 2.0 Appendix C: p(u) = (2u^3-3u^2+1)v0 + td(u^3-2u^2+u)b0 + (-2u^3+3u^2)v1 + td(u^3-u^2)a1."""
    td = t1 - t0
    u = (t - t0) / td
    return (
        (2 * u**3 - 3 * u**2 + 1) * v0
        + td * (u**3 - 2 * u**2 + u) * b0
        + (-2 * u**3 + 3 * u**2) * v1
        + td * (u**3 - u**2) * a1
    )


def ref_matrix(t, q, s):
    """4x4 T R S, built column by column from where R S takes the unit axes."""
    m = np.eye(4)
    for k in range(3):
        m[:3, k] = qrotate(q, np.eye(3)[k] * s[k])
    m[:3, 3] = t
    return m


def ref_globals(parents, locals_):
    def world(j):
        return locals_[j] if parents[j] < 0 else world(parents[j]) @ locals_[j]

    return [world(j) for j in range(len(parents))]


def ref_lbs(globals_, inverse_bind, joints, weights, rest):
    """v' = sum_i w_i (G[j_i] IBM[j_i]) v, one vertex at a time, weights divided by their sum."""
    out = np.zeros_like(rest)
    for v in range(rest.shape[0]):
        total = sum(weights[v])
        for j, w in zip(joints[v], weights[v], strict=True):
            out[v] += (w / total) * (globals_[j] @ inverse_bind[j] @ np.append(rest[v], 1.0))[:3]
    return out


# --- a small skeleton ------------------------------------------------------------------------------
def unit(q):
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q)


def skeleton(seed=0):
    """Four joints given in an order where a child comes before its parent."""
    rng = np.random.default_rng(seed)
    parents = [2, -1, 1, 2]  # 1 is the root, 2 its child, 0 and 3 children of 2
    translation = rng.normal(size=(4, 3))
    rotation = np.stack([unit(rng.normal(size=4)) for _ in range(4)])
    scale = rng.uniform(0.5, 1.5, size=(4, 3))
    inverse_bind = np.stack(
        [
            np.linalg.inv(ref_matrix(rng.normal(size=3), unit(rng.normal(size=4)), np.ones(3)))
            for _ in range(4)
        ]
    )
    inverse_bind[:, :3, :3] = inverse_bind[:, :3, :3] @ np.diag([1.0, 1.2, 0.9])
    rest = rng.normal(size=(7, 3))
    joints = rng.integers(0, 4, size=(7, 4))
    weights = rng.uniform(0.0, 1.0, size=(7, 4))
    weights /= weights.sum(axis=1, keepdims=True)
    return parents, translation, rotation, scale, inverse_bind, joints, weights, rest


def animated(interpolation="LINEAR", **options):
    parents, translation, rotation, scale, ibm, joints, weights, rest = skeleton()
    rng = np.random.default_rng(1)
    times = np.array([0.0, 0.4, 1.0, 2.0])
    rot = np.stack([unit(rng.normal(size=4)) for _ in range(4)])
    rot[2] = -rot[2]  # the same rotation, the long way round: slerp must take the short arc
    if interpolation == "CUBICSPLINE":
        rot = np.stack([rng.normal(size=(4, 4)) * 0.3, rot, rng.normal(size=(4, 4)) * 0.3], axis=1)
        trans = rng.normal(size=(4, 3, 3))
        sca = rng.uniform(0.5, 1.5, size=(4, 3, 3))
    else:
        trans, sca = rng.normal(size=(4, 3)), rng.uniform(0.5, 1.5, size=(4, 3))
    channels = (
        Channel(2, "rotation", torch.tensor(times), torch.tensor(rot), interpolation),
        Channel(0, "translation", torch.tensor(times), torch.tensor(trans), interpolation),
        Channel(3, "scale", torch.tensor(times), torch.tensor(sca), interpolation),
    )
    skin = Skin(parents, translation, rotation, scale, ibm, joints, weights, channels, **options)
    return skin, (parents, translation, rotation, scale, ibm, joints, weights, rest, times, rot, trans, sca)


def ref_sample(interpolation, times, values, s, rotation):
    if s <= times[0] or s >= times[-1]:
        value = values[0 if s <= times[0] else -1]
        value = value[1] if interpolation == "CUBICSPLINE" else value
        return unit(value) if rotation else value
    k = int(np.searchsorted(times, s, side="right")) - 1
    if interpolation == "STEP":
        return values[k]
    u = (s - times[k]) / (times[k + 1] - times[k])
    if interpolation == "CUBICSPLINE":
        value = ref_hermite(
            times[k], times[k + 1], values[k][1], values[k][2], values[k + 1][1], values[k + 1][0], s
        )
        return unit(value) if rotation else value
    if rotation:
        return ref_slerp(values[k], values[k + 1], u)
    return (1 - u) * values[k] + u * values[k + 1]


def ref_skin(interpolation, data, s):
    parents, translation, rotation, scale, ibm, joints, weights, rest, times, rot, trans, sca = data
    translation, rotation, scale = translation.copy(), rotation.copy(), scale.copy()
    rotation[2] = ref_sample(interpolation, times, rot, s, True)
    translation[0] = ref_sample(interpolation, times, trans, s, False)
    scale[3] = ref_sample(interpolation, times, sca, s, False)
    locals_ = [ref_matrix(translation[j], rotation[j], scale[j]) for j in range(4)]
    globals_ = ref_globals(parents, locals_)
    return np.stack(globals_), ref_lbs(globals_, ibm, joints, weights, rest)


# --- the tests -------------------------------------------------------------------------------------
@pytest.mark.parametrize("interpolation", ["LINEAR", "STEP", "CUBICSPLINE"])
@pytest.mark.parametrize("s", [-0.5, 0.0, 0.1, 0.4, 0.7, 1.5, 2.0, 3.0])
def test_skin_matches_the_definitions(interpolation, s):
    skin, data = animated(interpolation, loop=False)
    globals_, verts = ref_skin(interpolation, data, s)
    np.testing.assert_allclose(skin.joint_matrices(s).numpy(), globals_, atol=1e-12)
    moved = skin.verts(s, torch.tensor(data[7]))
    assert moved.dtype == torch.float64 and moved.shape == (7, 3)
    np.testing.assert_allclose(moved.numpy(), verts, atol=1e-12)


def test_channels_sharing_keys_sample_as_each_alone():
    """Rotation and translation channels on every joint, some sharing key times and interpolation,
    some not (a sampled group of several channels, groups of one): each joint's local TRS is its own
    channel's value by the reference at every time."""
    parents, translation, rotation, scale, ibm, joints, weights, _ = skeleton()
    rng = np.random.default_rng(4)
    shared, other = np.array([0.0, 0.3, 0.9, 1.6]), np.array([0.1, 0.5, 1.2])
    plan = [(0, shared, "LINEAR"), (1, shared, "LINEAR"), (2, other, "LINEAR"), (3, shared, "CUBICSPLINE")]
    channels, expected = [], []
    for joint, times, interpolation in plan:
        cubic = interpolation == "CUBICSPLINE"
        rot = np.stack([unit(rng.normal(size=4)) for _ in times])
        trans = rng.normal(size=(len(times), 3, 3) if cubic else (len(times), 3))
        if cubic:
            rot = np.stack([rng.normal(size=(len(times), 4)) * 0.3, rot, rng.normal(size=(len(times), 4))], 1)
        for path, values in (("rotation", rot), ("translation", trans)):
            channels.append(Channel(joint, path, torch.tensor(times), torch.tensor(values), interpolation))
            expected.append((joint, path, times, values, interpolation))
    skin = Skin(parents, translation, rotation, scale, ibm, joints, weights, channels, loop=False)
    assert len(skin.channel_groups) == 6  # (rotation, translation) x (shared LINEAR: two each, other, cubic)
    for s in (-0.2, 0.0, 0.15, 0.3, 0.55, 1.0, 1.4, 1.6, 2.0):
        trs = dict(zip(("translation", "rotation"), skin.local_trs(s)[:2], strict=True))
        for joint, path, times, values, interpolation in expected:
            reference = ref_sample(interpolation, times, values, s, path == "rotation")
            np.testing.assert_allclose(trs[path][joint].numpy(), reference, atol=1e-12)


def test_slerp_takes_the_short_arc_at_constant_speed():
    skin, data = animated("LINEAR", loop=False)
    q0, q1 = data[9][1], data[9][2]  # q1 was negated: the long way round as written
    angles = []
    for s in np.linspace(0.4, 1.0, 7):
        q = skin.local_trs(float(s))[1][2].numpy()
        angles.append(2 * math.acos(min(1.0, abs(float(q @ q0)))))
    total = 2 * math.acos(min(1.0, abs(float(q0 @ q1))))
    np.testing.assert_allclose(angles, np.linspace(0.0, total, 7), atol=1e-9)
    assert total < math.pi


def test_rest_pose_without_channels_is_the_bind_pose():
    """With inverse bind matrices the inverses of the rest globals, the rest pose leaves the mesh."""
    parents, translation, rotation, scale, _, joints, weights, rest = skeleton()
    locals_ = [ref_matrix(translation[j], rotation[j], scale[j]) for j in range(4)]
    ibm = np.stack([np.linalg.inv(g) for g in ref_globals(parents, locals_)])
    skin = Skin(parents, translation, rotation, scale, ibm, joints, weights)
    np.testing.assert_allclose(skin.verts(3.0, torch.tensor(rest)).numpy(), rest, atol=1e-12)


def test_skin_time_speed_offset_loop_and_hold():
    skin, data = animated("LINEAR", speed=2.0, offset_s=0.5)
    assert skin.duration == 2.0
    rest = torch.tensor(data[7])
    for t, s in ((0.0, 0.5), (1.0, 0.5), (0.6, 1.7), (-0.5, 1.5)):  # 2t + 0.5 wrapped into [0, 2)
        assert skin.skin_time(t) == pytest.approx(s)
        np.testing.assert_allclose(skin.verts(t, rest).numpy(), ref_skin("LINEAR", data, s)[1], atol=1e-12)
    held, _ = animated("LINEAR", loop=False)
    assert held.skin_time(5.0) == 5.0
    torch.testing.assert_close(held.verts(5.0, rest), held.verts(2.0, rest))


def test_scene_object_with_a_skin():
    mesh = box((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    num = mesh.verts.shape[0]
    joints = torch.zeros((num, 4), dtype=torch.int64)
    joints[:, 1] = 1
    weights = torch.zeros((num, 4), dtype=torch.float64)
    weights[:, 0] = 1.0
    weights[mesh.verts[:, 2] > 0, :2] = 0.5  # the top half bends with joint 1
    times = torch.tensor([0.0, 1.0], dtype=torch.float64)
    quarter = torch.tensor([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)]])
    skin = Skin(
        [-1, 0],
        torch.zeros(2, 3),
        torch.tensor([[0.0, 0.0, 0.0, 1.0]] * 2),
        torch.ones(2, 3),
        torch.eye(4).repeat(2, 1, 1),
        joints,
        weights,
        [Channel(1, "rotation", times, quarter)],
        loop=False,
    )
    obj = SceneObject("body", mesh, 1, Static((5.0, 0.0, 0.0)), deformation=skin)
    scene = Scene((obj,), CameraRig(CAM, Static()), num_frames=3, fps=1.0)
    verts, faces, _ = scene.world_triangles(1)
    rotated = mesh.verts @ torch.tensor(
        [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64
    )
    top = mesh.verts[:, 2] > 0
    expected = torch.where(top[:, None], 0.5 * (mesh.verts + rotated), mesh.verts)
    torch.testing.assert_close(verts, expected + torch.tensor([5.0, 0.0, 0.0], dtype=torch.float64))
    assert torch.equal(faces, scene.world_triangles(0)[1])
    bottom = ~top[mesh.faces].any(dim=1)  # faces bound to joint 0 alone: rigid
    assert torch.equal(scene.geometry.face_nonrigid, ~bottom)


def test_face_rigid_needs_one_rigid_joint_for_all_three_corners():
    joints = torch.tensor(
        [[0, 1, 0, 0], [0, 0, 0, 0], [1, 0, 0, 0], [2, 0, 0, 0], [2, 0, 0, 0], [2, 0, 0, 0]]
    )
    weights = torch.tensor([[1.0, 0, 0, 0], [0.5, 0.5, 0, 0], [1.0, 0, 0, 0]] + [[1.0, 0, 0, 0]] * 3)
    joints[0, 1] = 3  # a weight-0 influence elsewhere does not count
    times = torch.tensor([0.0, 1.0])
    scaling = Channel(2, "scale", times, torch.tensor([[1.0, 1, 1], [2.0, 2, 2]]))
    rest = dict(translation=torch.zeros(4, 3), rotation=torch.tensor([[0, 0, 0, 1.0]] * 4))
    faces = torch.tensor([[0, 0, 0], [0, 1, 0], [0, 2, 0], [3, 4, 5]])
    skin = Skin(
        [-1, 0, 0, 0],
        scale=torch.ones(4, 3),
        inverse_bind=torch.eye(4).repeat(4, 1, 1),
        joints=joints,
        weights=weights,
        **rest,
    )
    assert skin.face_rigid(faces).tolist() == [True, False, False, True]
    scaled = Skin(
        [-1, 0, 0, 0],
        scale=torch.ones(4, 3),
        inverse_bind=torch.eye(4).repeat(4, 1, 1),
        joints=joints,
        weights=weights,
        channels=[scaling],
        **rest,
    )
    assert scaled.face_rigid(faces).tolist() == [True, False, False, False]


def signed_volume(verts, faces):
    """The volume a closed surface bounds, positive when its faces wind outward (divergence theorem)."""
    p0, p1, p2 = (verts[faces[:, k]] for k in range(3))
    return float((p0 * torch.linalg.cross(p1, p2)).sum() / 6)


def test_face_solid_keeps_only_solids_moving_rigidly_on_one_joint():
    """Four closed boxes: on one turning joint alone (kept: it stays closed and outward, its volume the
    same at every time), blended over two joints, split between two joints, on a joint whose inverse
    bind matrix mirrors (all three opened, -1)."""
    from torchflow.scene.mesh import Mesh

    mesh = Mesh.concatenate([box((3.0 * k, 0.0, 0.0), (1.0, 1.0, 1.0)) for k in range(4)])
    assert mesh.face_solid.unique().tolist() == [0, 1, 2, 3]
    num = mesh.verts.shape[0]
    box_of = torch.arange(4).repeat_interleave(num // 4)
    joints = torch.zeros((num, 4), dtype=torch.int64)
    weights = torch.zeros((num, 4), dtype=torch.float64)
    weights[:, 0] = 1.0
    joints[box_of == 0, 0] = 1
    joints[box_of == 1, 1] = 1
    weights[box_of == 1, :2] = 0.5
    joints[(box_of == 2) & (mesh.verts[:, 2] > 0), 0] = 1
    joints[box_of == 3, 0] = 2
    inverse_bind = torch.eye(4, dtype=torch.float64).repeat(3, 1, 1)
    inverse_bind[2, 0, 0] = -1.0
    times = torch.tensor([0.0, 1.0], dtype=torch.float64)
    turn = torch.tensor([[0.0, 0.0, 0.0, 1.0], [0.0, math.sin(0.6), 0.0, math.cos(0.6)]])
    skin = Skin(
        [-1, 0, 0],
        torch.zeros(3, 3),
        torch.tensor([[0.0, 0.0, 0.0, 1.0]] * 3),
        torch.ones(3, 3),
        inverse_bind,
        joints,
        weights,
        [Channel(1, "rotation", times, turn)],
    )
    solid = skin.face_solid(mesh.faces, mesh.face_solid)
    assert solid.tolist() == [0] * 12 + [-1] * 36
    rest = signed_volume(mesh.verts, mesh.faces[:12])
    assert rest == pytest.approx(1.0)
    for t in (0.0, 0.3, 0.8):
        moved = skin.verts(t, mesh.verts)
        assert signed_volume(moved, mesh.faces[:12]) == pytest.approx(rest, rel=1e-12)
    assert signed_volume(skin.verts(0.0, mesh.verts), mesh.faces[36:]) < 0  # the mirrored box: inside out


def good():
    parents, translation, rotation, scale, ibm, joints, weights, _ = skeleton()
    return dict(
        parents=parents,
        translation=translation,
        rotation=rotation,
        scale=scale,
        inverse_bind=ibm,
        joints=joints,
        weights=weights,
    )


@pytest.mark.parametrize(
    "change, match",
    [
        (dict(joints=np.full((7, 4), 4)), r"joints\[0, 0\] = 4 is out of range: the skin has 4 joints"),
        (dict(joints=np.full((7, 4), -1)), r"joints\[0, 0\] = -1 is out of range"),
        (dict(weights=None), "weights is missing"),
        (dict(weights=np.zeros((0, 4)), joints=np.zeros((0, 4))), "empty"),
        (dict(weights=np.zeros((7, 4))), r"weights\[0\] are all 0"),
        (dict(weights=-np.ones((7, 4))), "negative weight"),
        (dict(weights=np.full((7, 4), np.nan)), "weights contains NaN or Inf"),
        (dict(weights=np.ones((7, 3))), r"weights must have shape \(7, 4\)"),
        (dict(translation=np.full((4, 3), np.inf)), "translation contains NaN or Inf"),
        (dict(inverse_bind=np.eye(4)), r"inverse_bind must have shape \(4, 4, 4\)"),
        (dict(parents=[2, -1, 3, 2]), "cycle"),
        (dict(parents=[2, -1, 7, 2]), r"parents\[2\] = 7 is out of range"),
        (dict(rotation=np.zeros((4, 4))), "zero quaternion"),
    ],
)
def test_bad_skins_are_refused(change, match):
    with pytest.raises(UserError, match=match):
        Skin(**(good() | change))


@pytest.mark.parametrize(
    "channel, match",
    [
        (
            Channel(4, "rotation", torch.tensor([0.0]), torch.tensor([[0.0, 0, 0, 1]])),
            r"channels\[0\].joint = 4",
        ),
        (Channel(0, "pose", torch.tensor([0.0]), torch.tensor([[0.0, 0, 0]])), r"channels\[0\].path"),
        (Channel(0, "scale", torch.tensor([0.0]), torch.tensor([[1.0, 1, 1]]), "BEZIER"), "interpolation"),
        (Channel(0, "scale", torch.tensor([0.0, 0.0]), torch.ones(2, 3)), "strictly increasing"),
        (Channel(0, "scale", torch.tensor([1.0, 0.0]), torch.ones(2, 3)), "strictly increasing"),
        (Channel(0, "scale", torch.tensor([0.0, np.nan]), torch.ones(2, 3)), "times contains NaN"),
        (Channel(0, "scale", torch.tensor([0.0, 1.0]), torch.full((2, 3), np.inf)), "values .* NaN or Inf"),
        (Channel(0, "rotation", torch.tensor([0.0, 1.0]), torch.ones(2, 3)), r"must have shape \(2, 4\)"),
        (Channel(0, "rotation", torch.tensor([0.0, 1.0]), torch.ones(2, 4), "CUBICSPLINE"), r"\(2, 3, 4\)"),
        (Channel(0, "rotation", torch.tensor([0.0]), torch.zeros(1, 4)), "zero quaternion"),
    ],
)
def test_bad_channels_are_refused(channel, match):
    with pytest.raises(UserError, match=match):
        Skin(**good(), channels=[channel])


def test_one_channel_per_joint_and_path():
    channel = Channel(0, "scale", torch.tensor([0.0]), torch.ones(1, 3))
    with pytest.raises(UserError, match=r"channels\[1\] animates joint 0's scale a second time"):
        Skin(**good(), channels=[channel, channel])


def test_weights_not_summing_to_one_are_normalised_with_a_warning():
    skin = good()
    with pytest.warns(UserWarning, match="the weights of 7 of 7 vertices do not sum to 1"):
        doubled = Skin(**(skin | dict(weights=skin["weights"] * 2)))
    torch.testing.assert_close(doubled.weights, torch.tensor(skin["weights"]))


def test_the_mesh_must_have_as_many_vertices():
    skin = Skin(**good())
    with pytest.raises(UserError, match="'body': deformation: the skin 'skin' has joints and weights for 7"):
        SceneObject("body", box((0.0, 0.0, 0.0), (1.0, 1.0, 1.0)), 1, deformation=skin)


def test_bad_time_and_speed():
    with pytest.raises(UserError, match="speed must be a finite number"):
        Skin(**good(), speed=float("nan"))
    with pytest.raises(UserError, match="t must be a finite real number"):
        Skin(**good()).verts(float("inf"), torch.zeros(7, 3))


def test_object_t_skeleton_places_the_skeleton():
    """v' = M (sum_i w_i G IBM) M^-1 v for object-frame v: a placed skin gives the placed vertices."""
    skin, data = animated("LINEAR", loop=False)
    placement = ref_matrix(np.array([1.0, -2.0, 0.5]), unit([0.1, 0.7, -0.2, 0.6]), np.array([2.0, 1.0, 0.5]))
    _, parents, translation, rotation, scale, ibm, joints, weights = (None, *data[:7])
    placed = Skin(parents, translation, rotation, scale, ibm, joints, weights, skin.channels, loop=False,
                  object_T_skeleton=placement)  # fmt: skip
    rest = np.c_[data[7], np.ones(7)] @ placement.T
    expected = np.c_[ref_skin("LINEAR", data, 0.7)[1], np.ones(7)] @ placement.T
    np.testing.assert_allclose(
        placed.verts(0.7, torch.tensor(rest[:, :3])).numpy(), expected[:, :3], atol=1e-12
    )
    spin = Channel(0, "rotation", torch.tensor([0.0, 1.0]), torch.tensor([[0.0, 0, 0, 1], [0.0, 0, 1, 0]]))
    turning = dict(good() | dict(scale=np.ones((4, 3)), parents=[-1, 0, 0, 0]), channels=[spin])
    assert bool(Skin(**turning).rigid_joints().all())
    squashed = Skin(**turning, object_T_skeleton=np.diag([2.0, 1.0, 1.0, 1.0]))
    assert not bool(squashed.rigid_joints().any())  # a rotation below a non-uniform placement shears
    with pytest.raises(UserError, match="object_T_skeleton must be an invertible affine"):
        Skin(**good(), object_T_skeleton=np.zeros((4, 4)))
