"""The motions of scene files' parts on their object: `[[objects.parts]]` that spin (`spin_axis`,
`spin_rate_deg_s`, `spin_centre`, `spin_phase_deg`), follow keyframes of their own
(`[objects.parts.keyframes]`) or roll as wheels (`wheel = true`, `radius`, `steer = true`,
`wheelbase`), optionally riding on an earlier part (`parent`), named by `name`; and the wheels of the
vehicle kinds ("car", "van", "bus", "truck", `torchflow.scene.builders.vehicles`), which roll and steer
by themselves.

`read_part_motion` reads those keys of one part (before its table is finished, so that the check for
unknown keys knows them); `part_motion` makes the object's `torchflow.scene.parts.PartMotion` once its
trajectory is known (a wheel rolls on it). The keys are documented in scenes/README.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from torchflow.scene.builders.vehicles import VEHICLE_KINDS, WHEEL_NAMES, build_vehicle
from torchflow.scene.loading.schema import Table
from torchflow.scene.mesh import Mesh
from torchflow.scene.parts import Part, PartMotion, Rolling, Spin

__all__ = ["MOTION_KEYS", "PartSpec", "part_motion", "read_part_motion"]

MOTION_KEYS = ("spin_axis", "keyframes", "wheel")
"""The keys that make a part move on its object; a part has at most one of them."""


@dataclass(frozen=True)
class PartSpec:
    """What one part's keys say: its name, its parent's name, how to make its motion given the object's
    trajectory, and which of the part's vertices move (None: all)."""

    table: Table
    name: str
    parent: str | None
    make: object  # trajectory -> motion
    verts: torch.Tensor | None = None


def read_part_motion(part: Table, mesh: Mesh, index: int, keyframes) -> list[PartSpec]:
    """The motion keys of one `[[objects.parts]]` table (or of an object given as one part): no spec when
    it has none (it moves with the object), one for a moving part, four for a vehicle kind's wheels.

    Args:
        part: the part's table (not yet finished).
        mesh: the part's mesh, placed in the object frame (a wheel's default centre and radius).
        index: the part's position in the object's parts (its default name, "part-<index>").
        keyframes: the scene file's reader of a keyframes table (Table -> `Keyframes`).
    """
    given = [key for key in MOTION_KEYS if part.has(key)]
    if part.data.get("kind") in VEHICLE_KINDS:
        return _vehicle_wheels(part, given)
    name = part.string("name", f"part-{index}")
    parent = part.string("parent") if part.has("parent") else None
    if not given:
        for key in ("spin_rate_deg_s", "spin_centre", "spin_phase_deg", "steer", "wheelbase"):
            if part.has(key):
                raise part.error(key, "a moving part: spin_axis, [keyframes] or wheel = true with it")
        if parent is not None:
            raise part.error("parent", "a moving part (spin_axis, [keyframes] or wheel = true) to ride on it")
        return []
    if len(given) > 1:
        raise part.error(given[1], f"one motion per part: {given[0]} is given too")
    if given[0] == "spin_axis":
        spin = part.build(
            "spin_axis",
            Spin,
            part.vector("spin_axis", 3),
            part.number("spin_rate_deg_s"),
            part.vector("spin_centre", 3, (0.0, 0.0, 0.0)),
            part.number("spin_phase_deg", 0.0),
        )
        return [PartSpec(part, name, parent, lambda trajectory: spin)]
    if given[0] == "keyframes":
        keys = part.table("keyframes")
        motion = part.build("keyframes", keyframes, keys)
        keys.finish()
        return [PartSpec(part, name, parent, lambda trajectory: motion)]
    if not part.boolean("wheel"):
        raise part.error("wheel", "true (a rolling wheel); leave the key out for a part that does not roll")
    low, high = mesh.verts.amin(0), mesh.verts.amax(0)
    centre = part.vector("spin_centre", 3, tuple(((low + high) / 2).tolist()))
    radius = part.number("radius", float(high[2] - low[2]) / 2, positive=True)
    wheelbase = None
    if part.boolean("steer", False):
        wheelbase = part.number("wheelbase", 2 * abs(centre[0]), positive=True)
    elif part.has("wheelbase"):
        raise part.error("wheelbase", "steer = true with it (the wheelbase of a steering wheel)")

    def make(trajectory):
        return part.build("wheel", Rolling, trajectory, radius, centre, wheelbase)

    return [PartSpec(part, name, parent, make)]


def _vehicle_wheels(part: Table, given: list[str]) -> list[PartSpec]:
    """The four wheels of a vehicle kind, rolling on the object's trajectory, the front ones steering
    (`Vehicle.wheel_motion`), named "wheel_front_left" .. (after "<name>." where the part has a name)."""
    for key in (*given, "parent", "rotation_deg", "scale", "transform"):
        if part.has(key):
            raise part.error(key, "no such key on a vehicle (its wheels roll by themselves; place it with "
                             "translation and turn it with its trajectory)")  # fmt: skip
    vehicle = part.build("kind", build_vehicle, part.data["kind"], part.integer("seed", 0, minimum=0))
    prefix = part.string("name") + "." if part.has("name") else ""
    offset = part.vector("translation", 3, (0.0, 0.0, 0.0))
    return [
        PartSpec(
            part, prefix + name, None, lambda trajectory, k=k: vehicle.wheel(k, trajectory, offset), verts
        )
        for k, (name, verts) in enumerate(zip(WHEEL_NAMES, vehicle.wheel_verts, strict=True))
    ]


def part_motion(specs: list[list[PartSpec]], meshes: list[Mesh], trajectory) -> PartMotion | None:
    """The object's PartMotion from its parts' specs (`read_part_motion`, none for a part that moves with
    the object) and their meshes in the order concatenated, on the object's `trajectory`; None when no
    part moves."""
    parts, first = [], 0
    for part_specs, mesh in zip(specs, meshes, strict=True):
        count = mesh.verts.shape[0]
        for spec in part_specs:
            verts = torch.arange(first, first + count) if spec.verts is None else first + spec.verts
            parts.append((spec, Part(spec.name, verts, spec.make(trajectory), spec.parent)))
        first += count
    if not parts:
        return None
    known: set[str] = set()
    for spec, part in parts:
        if part.name in known:
            raise spec.table.error("name", "a name no other moving part of the object has", part.name)
        if part.parent is not None and part.parent not in known:
            raise spec.table.error(
                "parent", f"the name of an earlier moving part of the object ({sorted(known)})", part.parent
            )
        known.add(part.name)
    return parts[0][0].table.build("name", PartMotion, [part for _, part in parts])
