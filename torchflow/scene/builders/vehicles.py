"""Vehicles: cars, vans, buses and trucks with a body, a cabin with windows, lights and four wheels that
roll and steer.

Each builder returns a `Vehicle`: its mesh in its own frame (ISO 8855: x forward, y left, z up, metres;
the origin on the ground below the middle of the body, so the wheels stand on z = 0) and its wheels, which
`Vehicle.scene_object` turns into a `torchflow.scene.parts.PartMotion` on the vehicle's trajectory: every
wheel rolls without slipping (`Rolling`), the front ones steer with the path's curvature. Every part is a
closed solid; the windows are `Material.GLASS`, the body one of `PAINTS`, tyres `TYRE` with a
five-sided `KERB`-grey hub (so that a turning wheel is seen to turn), head lamps `KERB`, rear lamps the
other paint. Every face has the vehicle's class: CAR for a car and a van (Cityscapes counts vans as cars),
BUS, TRUCK.

The seed draws the proportions within the ranges of `PROPORTIONS` (each uniform, per kind) and the paint
(either of `PAINTS`), deterministically: the same (kind, seed) gives the same vehicle.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import torch

from torchflow.arguments import check_seed
from torchflow.errors import UserError
from torchflow.scene import primitives
from torchflow.scene.classes import SemanticClass
from torchflow.scene.materials import PAINTS, Material
from torchflow.scene.mesh import Mesh
from torchflow.scene.parts import Part, PartMotion, Rolling
from torchflow.scene.scene import SceneObject

__all__ = ["PROPORTIONS", "VEHICLE_CLASSES", "VEHICLE_KINDS", "WHEEL_NAMES", "Vehicle", "build_vehicle",
           "bus", "car", "truck", "van"]  # fmt: skip

VEHICLE_KINDS = ("car", "van", "bus", "truck")
VEHICLE_CLASSES = {
    "car": SemanticClass.CAR,
    "van": SemanticClass.CAR,
    "bus": SemanticClass.BUS,
    "truck": SemanticClass.TRUCK,
}
"""The class of every face of each kind (Cityscapes: a van is a car)."""
PROPORTIONS = {
    "car": {"length": (3.8, 4.8), "width": (1.7, 1.9), "height": (1.4, 1.55), "wheel_radius": (0.3, 0.34)},
    "van": {"length": (4.8, 5.6), "width": (1.9, 2.05), "height": (1.9, 2.3), "wheel_radius": (0.32, 0.36)},
    "bus": {"length": (10.0, 12.5), "width": (2.45, 2.55), "height": (2.9, 3.2),
            "wheel_radius": (0.48, 0.52)},
    "truck": {"length": (7.0, 9.0), "width": (2.3, 2.5), "height": (3.0, 3.6), "wheel_radius": (0.45, 0.5)},
}  # fmt: skip
"""Per kind, the (min, max) metres each dimension is drawn from: overall length (lamps included), width
(wheels included), height and wheel radius."""
WHEEL_NAMES = ("wheel_front_left", "wheel_front_right", "wheel_rear_left", "wheel_rear_right")
"""The wheels' part names, in the order of `Vehicle.wheel_verts`."""
TYRE_WIDTH = {"car": 0.22, "van": 0.24, "bus": 0.3, "truck": 0.3}
TYRE_SIDES = 12
HUB_SIDES = 5


@dataclass(frozen=True, eq=False)
class Vehicle:
    """A built vehicle: its mesh and its wheels.

    Attributes:
        kind: one of `VEHICLE_KINDS`.
        mesh: the whole vehicle in its own frame (module docstring).
        wheel_verts: per wheel, (N,) int64 indices of its vertices in `mesh` (front left, front right,
            rear left, rear right).
        wheel_centres: (4, 3) float64 the wheels' centres, in the same order.
        wheel_radius: metres.
        wheelbase: the distance between the axles, metres.
    """

    kind: str
    mesh: Mesh
    wheel_verts: tuple[torch.Tensor, ...]
    wheel_centres: torch.Tensor
    wheel_radius: float
    wheelbase: float

    @property
    def size(self) -> tuple[float, float, float]:
        """(length, width, height) of the mesh's box, metres."""
        extent = self.mesh.verts.amax(0) - self.mesh.verts.amin(0)
        return tuple(float(v) for v in extent)

    def wheel(self, k: int, trajectory, offset=(0.0, 0.0, 0.0)) -> Rolling:
        """Wheel k's motion on `trajectory` (the vehicle's world_T_object(t)): rolling, and steering for
        the front ones (k < 2, `Rolling` with the wheelbase); `offset` (3,) moves its centre, for a vehicle
        placed off its own origin."""
        centre = (self.wheel_centres[k] + torch.as_tensor(offset, dtype=torch.float64)).tolist()
        return Rolling(trajectory, self.wheel_radius, centre, self.wheelbase if k < 2 else None)

    def wheel_motion(self, trajectory) -> PartMotion:
        """The wheels as parts (`WHEEL_NAMES`) rolling on `trajectory`, the front ones steering (`wheel`)."""
        parts = zip(WHEEL_NAMES, self.wheel_verts, strict=True)
        return PartMotion(
            [Part(name, verts, self.wheel(k, trajectory)) for k, (name, verts) in enumerate(parts)]
        )

    def scene_object(self, name: str, object_id: int, trajectory) -> SceneObject:
        """The vehicle on `trajectory`: with turning wheels (`wheel_motion`) when the trajectory moves,
        rigid (wheels still, no deformation to evaluate) when it does not (a parked vehicle)."""
        moving = getattr(trajectory, "moving", True)
        motion = self.wheel_motion(trajectory) if moving else None
        return SceneObject(name, self.mesh, object_id, trajectory, deformation=motion)


def _draws(kind: str, seed: int) -> dict[str, float]:
    fold = hashlib.blake2b(f"vehicle:{kind}:{seed}".encode(), digest_size=4).digest()
    gen = torch.Generator().manual_seed(int.from_bytes(fold, "little"))
    u = torch.rand(len(PROPORTIONS[kind]) + 1, generator=gen, dtype=torch.float64).tolist()
    values = {
        name: low + (high - low) * x
        for (name, (low, high)), x in zip(PROPORTIONS[kind].items(), u[:-1], strict=True)
    }
    values["paint"] = float(PAINTS[int(u[-1] < 0.5)])
    return values


def _wheel(centre, radius: float, width: float) -> Mesh:
    """A tyre (a 12-sided prism along y) and a hub (a 5-sided prism 1 cm wider on each side), two solids."""
    tyre = primitives.prism(centre, radius, width, TYRE_SIDES, Material.TYRE)
    hub = primitives.prism(centre, 0.55 * radius, width + 0.02, HUB_SIDES, Material.KERB)
    return Mesh.concatenate([tyre, hub])


def _assemble(kind: str, shell: Mesh, length: float, width: float, radius: float, axles) -> Vehicle:
    """The shell (body, cabin, lamps) and four wheels at axles (front x, rear x), labelled with the
    kind's class."""
    tyre = TYRE_WIDTH[kind]
    y = width / 2 - tyre / 2 - 0.01  # the hub's outer cap on the vehicle's side
    centres = torch.tensor(
        [[axles[0], y, radius], [axles[0], -y, radius], [axles[1], y, radius], [axles[1], -y, radius]],
        dtype=torch.float64,
    )
    wheels = [_wheel(c.tolist(), radius, tyre) for c in centres]
    first = shell.verts.shape[0]
    wheel_verts = []
    for wheel in wheels:
        wheel_verts.append(torch.arange(first, first + wheel.verts.shape[0]))
        first += wheel.verts.shape[0]
    mesh = Mesh.concatenate([shell, *wheels]).labelled(VEHICLE_CLASSES[kind])
    return Vehicle(kind, mesh, tuple(wheel_verts), centres, radius, axles[0] - axles[1])


def _lamps(length: float, width: float, z: float, paint: int) -> tuple[list, list, list]:
    """Head lamps (KERB) and rear lamps (the other paint), 1 cm proud of the body's ends at height z."""
    rear = int(PAINTS[1] if paint == int(PAINTS[0]) else PAINTS[0])
    y = width / 2 - 0.3
    centres = [(sx * (length / 2 - 0.02), sy * y, z) for sx in (1.0, -1.0) for sy in (1.0, -1.0)]
    sizes = [(0.04, 0.26, 0.12)] * 4
    return centres, sizes, [Material.KERB, Material.KERB, rear, rear]


def _passenger(kind: str, seed: int) -> Vehicle:
    """A car or a van: a body between the wheels' tops, a glass cabin and a paint roof over it (a van's
    load space painted over its rear windows), lamps at both ends."""
    d = _draws(kind, seed)
    length, width, height, radius, paint = d["length"], d["width"], d["height"], d["wheel_radius"], d["paint"]
    body_length, body_width = length - 0.02, width - 0.04  # the lamps stand 1 cm proud; the hubs' caps too
    clearance = 0.5 * radius
    belt = clearance + (0.6 if kind == "car" else 0.45) * (height - clearance)
    roof = 0.06
    cabin = (-0.32 * length, 0.2 * length) if kind == "car" else (-0.49 * length, 0.3 * length)
    cabin_width = 0.9 * body_width
    centres = [
        (0.0, 0.0, (clearance + belt) / 2),
        ((cabin[0] + cabin[1]) / 2, 0.0, (belt + height - roof) / 2),
        ((cabin[0] + cabin[1]) / 2, 0.0, height - roof / 2),
    ]
    sizes = [
        (body_length, body_width, belt - clearance),
        (cabin[1] - cabin[0], cabin_width, height - roof - belt),
        (cabin[1] - cabin[0] + 0.04, cabin_width + 0.04, roof),
    ]
    materials = [paint, Material.GLASS, paint]
    if kind == "van":  # the load space: paint over the glass from the rear to behind the front doors
        back, front = cabin[0] - 0.01, 0.02 * length
        centres.append(((back + front) / 2, 0.0, (belt + height - roof) / 2))
        sizes.append((front - back, cabin_width + 0.02, height - roof - belt))
        materials.append(paint)
    lamps = _lamps(length, body_width, belt - 0.12, int(paint))
    shell = primitives.boxes(centres + lamps[0], sizes + lamps[1], materials + lamps[2])
    axles = (0.31 * length, -0.3 * length) if kind == "car" else (0.33 * length, -0.3 * length)
    return _assemble(kind, shell, length, width, radius, axles)


def car(seed: int = 0) -> Vehicle:
    """A car: length 3.8-4.8 m (lamps included), width 1.7-1.9 m (wheels included), height 1.4-1.55 m,
    wheels of radius 0.30-0.34 m (0.22 m wide) at 0.31 and -0.30 of the length, class CAR; a cabin of
    glass from -0.32 to 0.2 of the length above the belt line (60 % of the height above the body's
    underside at half a wheel radius), a 6 cm roof. 356 triangles."""
    return _passenger("car", check_seed(seed))


def van(seed: int = 0) -> Vehicle:
    """A van: length 4.8-5.6 m, width 1.9-2.05 m, height 1.9-2.3 m, wheels of radius 0.32-0.36 m at 0.33
    and -0.30 of the length, class CAR (Cityscapes counts vans as cars); windows only in front of the
    load space (windscreen and front side windows). 368 triangles."""
    return _passenger("van", check_seed(seed))


def bus(seed: int = 0) -> Vehicle:
    """A bus: length 10-12.5 m, width 2.45-2.55 m, height 2.9-3.2 m, wheels of radius 0.48-0.52 m 2.6 m
    behind the front and 3.0 m ahead of the rear, class BUS; a band of windows along the whole length
    above a belt line at 35 % of the height, a windscreen at the front. 356 triangles."""
    d = _draws("bus", check_seed(seed))
    length, width, height, radius, paint = d["length"], d["width"], d["height"], d["wheel_radius"], d["paint"]
    body_length, body_width = length - 0.02, width - 0.04
    clearance, roof = 0.6 * radius, 0.12
    belt = clearance + 0.35 * (height - clearance)
    cabin = (-length / 2 + 0.15, length / 2 - 0.04)
    centres = [
        (0.0, 0.0, (clearance + belt) / 2),
        ((cabin[0] + cabin[1]) / 2, 0.0, (belt + height - roof) / 2),
        ((cabin[0] + cabin[1]) / 2, 0.0, height - roof / 2),
    ]
    sizes = [
        (body_length, body_width, belt - clearance),
        (cabin[1] - cabin[0], body_width - 0.04, height - roof - belt),
        (cabin[1] - cabin[0] + 0.03, body_width - 0.02, roof),
    ]
    lamps = _lamps(length, body_width, clearance + 0.3, int(paint))
    shell = primitives.boxes(centres + lamps[0], sizes + lamps[1], [paint, Material.GLASS, paint] + lamps[2])
    return _assemble("bus", shell, length, width, radius, (length / 2 - 2.6, -length / 2 + 3.0))


def truck(seed: int = 0) -> Vehicle:
    """A rigid truck: length 7-9 m, width 2.3-2.5 m, height 3.0-3.6 m (the load box's top), wheels of
    radius 0.45-0.5 m 1.3 m behind the front and 1.6 m ahead of the rear, class TRUCK; a cab 1.9 m long
    and 2.7 m high at the front (windows in its upper 40 %), a load box from the rear to 0.1 m behind the
    cab on a dark chassis. 368 triangles."""
    d = _draws("truck", check_seed(seed))
    length, width, height, radius, paint = d["length"], d["width"], d["height"], d["wheel_radius"], d["paint"]
    body_length, body_width = length - 0.02, width - 0.04
    front, cab_back, cab_height = body_length / 2, body_length / 2 - 1.9, 2.7
    clearance = 0.6 * radius
    belt = cab_height - 0.4 * (cab_height - clearance)
    load = (-body_length / 2, cab_back - 0.1)
    other = int(PAINTS[1] if int(paint) == int(PAINTS[0]) else PAINTS[0])
    centres = [
        ((front + cab_back) / 2, 0.0, (clearance + belt) / 2),
        ((front + cab_back) / 2, 0.0, (belt + cab_height) / 2),
        ((load[0] + load[1]) / 2, 0.0, (1.1 + height) / 2),
        ((load[0] + cab_back) / 2, 0.0, (clearance + 1.1) / 2),
    ]
    sizes = [
        (front - cab_back, body_width, belt - clearance),
        (front - cab_back - 0.1, body_width - 0.06, cab_height - belt),
        (load[1] - load[0], body_width, height - 1.1),
        (cab_back - load[0], body_width - 0.5, 1.1 - clearance),
    ]
    lamps = _lamps(length, body_width, clearance + 0.35, int(paint))
    shell = primitives.boxes(
        centres + lamps[0], sizes + lamps[1], [paint, Material.GLASS, other, Material.TYRE] + lamps[2]
    )
    return _assemble("truck", shell, length, width, radius, (length / 2 - 1.3, -length / 2 + 1.6))


_BUILDERS = {"car": car, "van": van, "bus": bus, "truck": truck}


def build_vehicle(kind: str, seed: int = 0) -> Vehicle:
    """The vehicle of `kind` (one of `VEHICLE_KINDS`) and `seed`."""
    if kind not in _BUILDERS:
        raise UserError(f"kind must be one of {VEHICLE_KINDS}, got {kind!r}")
    return _BUILDERS[kind](seed)
