"""Pedestrians and cyclists (`torchflow.scene.builders.people`, `cyclists`, `body`): documented sizes and
classes, determinism by seed, and the kinematics: a stance foot still in the world, arms in
counter-phase, wheels rolling without slipping, cranks at the gear ratio, feet on the pedals."""

from __future__ import annotations

import math

import pytest
import torch

from torchflow.camera import Intrinsics
from torchflow.errors import UserError
from torchflow.scene import CameraRig, Scene
from torchflow.scene.builders.body import JOINTS, Looks, body
from torchflow.scene.builders.cyclists import BIKE_JOINTS, WHEEL_RADIUS, cyclist
from torchflow.scene.builders.people import DUTY, cadence, pedestrian, stride_length
from torchflow.scene.classes import SemanticClass as C
from torchflow.scene.trajectory import CameraAxes, Static
from torchflow.truth import render_pair

J = {name: k for k, name in enumerate(JOINTS)}
B = len(BIKE_JOINTS)


def scene_of(*objects, frames: int = 2) -> Scene:
    size = (48, 64)
    intrinsics = Intrinsics(40.0, 40.0, size[1] / 2, size[0] / 2, size[1], size[0])
    camera = CameraRig(intrinsics, CameraAxes(Static((-6.0, 0.0, 1.2))))
    return Scene(tuple(objects), camera, frames, fps=24.0)


def world_verts(obj, t: float) -> torch.Tensor:
    """(V, 3) world vertices of one object at time t seconds, through `Scene.world_triangles`."""
    scene = scene_of(obj, frames=10**6)
    return scene.world_triangles(t * scene.fps)[0]


def test_body_box_joints_and_classes():
    person = body(1.8, 1.0, Looks())
    low, high = person.mesh.verts.min(0).values, person.mesh.verts.max(0).values
    assert abs(float(low[2])) < 1e-12 and abs(float(high[2]) - 1.8) < 1e-9
    assert abs(float(low[0]) + 0.085 * 1.8) < 1e-9 and abs(float(high[0]) - 0.112 * 1.8) < 1e-9
    assert float(person.mesh.verts[:, 1].abs().max()) <= 0.17 * 1.8
    assert person.joints_at.shape == (len(JOINTS), 3)
    assert torch.allclose(person.weights.sum(1), torch.ones(person.weights.shape[0], dtype=torch.float64))
    assert set(person.mesh.face_class.tolist()) == {int(C.PERSON)}
    assert abs(person.thigh - 0.245 * 1.8) < 1e-9 and abs(person.shin - 0.246 * 1.8) < 1e-9
    wider = body(1.8, 1.3)
    assert float(wider.mesh.verts[:, 1].abs().max()) > float(person.mesh.verts[:, 1].abs().max())


def test_stride_and_cadence_follow_alexander():
    # lambda / h = 2.3 (v^2 / (g h))^0.3, Alexander (1976)
    h, v = 0.9, 1.4
    assert stride_length(v, h) == pytest.approx(2.3 * h * (v * v / (9.81 * h)) ** 0.3, rel=1e-12)
    assert cadence(v, h) == pytest.approx(v / stride_length(v, h), rel=1e-12)
    assert 100 < 2 * 60 * cadence(v, h) < 130  # steps per minute of adults at 1.4 m/s


def test_deterministic_by_seed():
    a, b, c = (pedestrian("p", 1, (0.0, 0.0, 0.0), seed=s) for s in (5, 5, 6))
    assert torch.equal(a.mesh.verts, b.mesh.verts) and torch.equal(a.mesh.vertex_colour, b.mesh.vertex_colour)
    assert not torch.equal(a.mesh.vertex_colour, c.mesh.vertex_colour)
    assert torch.equal(world_verts(a, 0.37), world_verts(b, 0.37))
    r, s = cyclist("c", 1, (0.0, 0.0, 0.0), seed=2), cyclist("c", 1, (0.0, 0.0, 0.0), seed=2)
    assert torch.equal(r.mesh.verts, s.mesh.verts)
    assert torch.equal(r.deformation.verts(0.3, r.mesh.verts), s.deformation.verts(0.3, s.mesh.verts))


@pytest.mark.parametrize("speed, heading", [(0.8, 0.0), (1.4, 30.0), (2.0, -120.0)])
def test_stance_foot_stays_still(speed, heading):
    walker = pedestrian("p", 1, (2.0, 1.0, 0.15), heading, speed, seed=1, height=1.7)
    skin = walker.deformation
    period = skin.duration
    foot = (skin.joints[:, 0] == J["ankle_l"]) & (skin.weights[:, 0] == 1.0)  # the left shoe
    dt = 1e-3
    for phase in (0.05, 0.2, 0.35, 0.5, 0.55):  # the left foot is on the ground for phase < DUTY
        t = phase * period
        here, there = world_verts(walker, t)[foot], world_verts(walker, t + dt)[foot]
        velocity = (there - here).norm(dim=1).max() / dt
        assert float(velocity) < 0.02 * speed
        assert float(here[:, 2].min()) == pytest.approx(0.15, abs=1e-3)  # the sole on the ground
    t = (DUTY + 1) / 2 * period  # mid-swing: the foot passes the body, at about twice its speed
    swing = (world_verts(walker, t + dt)[foot] - world_verts(walker, t)[foot]).mean(0) / dt
    assert float(swing.norm()) > 1.5 * speed


def test_arms_swing_against_the_legs():
    walker = pedestrian("p", 1, (0.0, 0.0, 0.0), 0.0, 1.4, seed=0)
    m = walker.deformation.joint_matrices(0.0)  # the left heel strikes: left leg forward
    left_foot, right_foot = float(m[J["ankle_l"], 0, 3]), float(m[J["ankle_r"], 0, 3])
    hand = [
        float((m[J[f"elbow_{s}"]] @ torch.tensor([0.0, 0.0, -0.18, 1.0], dtype=torch.float64))[0])
        for s in "lr"
    ]
    assert left_foot > right_foot
    assert hand[0] < float(m[J["shoulder_l"], 0, 3]) < float(m[J["shoulder_r"], 0, 3]) + 1e-9 < hand[1]


def test_wheels_roll_without_slipping_and_cranks_follow_the_gear():
    speed = 6.0
    rider = cyclist("c", 1, (0.0, 0.0, 0.0), 0.0, speed, gear=(48, 16), seed=3)
    skin = rider.deformation
    omega = speed / WHEEL_RADIUS
    dt, t = 1e-4, 0.4
    here, there = world_verts(rider, t), world_verts(rider, t + dt)
    velocity = (there - here) / dt
    for joint in (1, 2):
        wheel = (skin.joints[:, 0] == joint) & (skin.weights[:, 0] == 1.0)
        axle = skin.joint_matrices(t)[joint, :3, 3] + torch.tensor([speed * t, 0.0, 0.0], dtype=torch.float64)
        contact = axle - torch.tensor([0.0, 0.0, WHEEL_RADIUS], dtype=torch.float64)
        # rigid rolling about the contact point: v = omega y × (p - contact), zero at the ground
        rolling = omega * torch.linalg.cross(
            torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64).expand(int(wheel.sum()), 3),
            here[wheel] - contact,
        )
        assert float((velocity[wheel] - rolling).norm(dim=1).max()) < 1e-2 * speed
        lowest = here[wheel][:, 2].argmin()
        assert float(here[wheel][lowest, 2]) == pytest.approx(0.0, abs=0.01)
        assert float(velocity[wheel][lowest].norm()) < 0.12 * speed  # a tyre corner near the ground
    turn = [skin.joint_matrices(t + s) for s in (0.0, dt)]
    angle = [math.atan2(float(m[j, 0, 2]), float(m[j, 0, 0])) for m in turn for j in (1, 3)]
    wheel_rate, crank_rate = (angle[2] - angle[0]) / dt, (angle[3] - angle[1]) / dt
    assert wheel_rate == pytest.approx(omega, rel=1e-6)
    assert crank_rate == pytest.approx(omega * 16 / 48, rel=1e-6)


def test_feet_stay_on_the_pedals_and_parts_are_rigid():
    rider = cyclist("c", 1, (0.0, 0.0, 0.0), 0.0, 4.0, seed=1, phase=0.3)
    skin = rider.deformation
    offsets = []
    for t in torch.linspace(0.0, skin.duration, 23).tolist():
        m = skin.joint_matrices(t)
        for side, pedal in (("l", 4), ("r", 5)):
            offsets.append(m[B + J[f"ankle_{side}"], :3, 3] - m[pedal, :3, 3])
            # the foot level: its x axis stays the frame's
            assert float((m[B + J[f"ankle_{side}"], :3, 0] - torch.tensor([1.0, 0.0, 0.0])).norm()) < 1e-3
    offsets = torch.stack(offsets)
    assert float((offsets - offsets[0]).norm(dim=1).max()) < 2e-3
    classes = rider.mesh.face_class
    rigid = skin.face_rigid(rider.mesh.faces)
    assert set(classes.tolist()) == {int(C.RIDER), int(C.BICYCLE)}
    assert bool(rigid[classes == C.BICYCLE].all()) and not bool(rigid[classes == C.RIDER].all())


@pytest.mark.parametrize(
    "call",
    [
        lambda: pedestrian("p", 1, (0, 0, 0), speed=3.5),
        lambda: pedestrian("p", 1, (0, 0, 0), phase=1.0),
        lambda: pedestrian("p", 1, (0, 0, 0), height=3.0),
        lambda: body(1.7, 0.2),
        lambda: Looks(shirt=(1.2, 0.0, 0.0)),
        lambda: Looks(skin=0.5),
        lambda: cyclist("c", 1, (0, 0, 0), speed=30.0),
        lambda: cyclist("c", 1, (0, 0, 0), gear=(44, 0)),
        lambda: cyclist("c", 1, (0, 0, 0), gear=44),
        lambda: cyclist("c", 1, (0, 0, 0), seed=-1),
    ],
)
def test_bad_arguments(call):
    with pytest.raises(UserError):
        call()


def test_standing_person_and_rendered_classes():
    standing = pedestrian("s", 1, (0.0, 1.2, 0.0), 180.0, 0.0, seed=2)
    assert not standing.trajectory.moving
    assert standing.deformation is None
    rider = cyclist("c", 2, (0.5, -1.2, 0.0), 90.0, 3.0, seed=4)
    class_id = render_pair(scene_of(standing, rider), 0, outputs=("class_id",))["class_id"]
    assert {int(C.PERSON), int(C.RIDER), int(C.BICYCLE), int(C.SKY)} <= set(class_id.unique().tolist())
