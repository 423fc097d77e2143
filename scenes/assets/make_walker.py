"""Write scenes/assets/walker.glb: a skinned walking figure, 1.75 m tall, with a looping walk.

    python3 scenes/assets/make_walker.py

Made here, for torchflow's scenes, tests and docs, under the project's licence (LICENSE), by the small
GLB writer below (a JSON chunk and a binary chunk, glTF 2.0); the bytes are the same on every run.

The figure is in glTF's axes: +Y up, +Z its front (the way it walks), +X its left; it stands on y = 0.
Seventeen joints (hips, spine, chest, neck, head; per side upper arm, forearm, hand, thigh, shin, foot)
carry tubes for the torso and limbs, a sphere for the head with a nose towards +Z, and boxes for the
hands and feet, in four materials (skin, shirt, trousers, shoes). A tube's ring nearest its parent
joint is weighted half to the parent, so elbows, knees, hips and shoulders bend smoothly; everything
else is bound to one joint with weight 1 (the head, hands and feet move rigidly).

Animations: "walk", one gait cycle of `CYCLE_S` seconds (two steps) in place, for a scene that moves the
figure at `STRIDE_M / CYCLE_S` m/s (times its animation speed). Each foot stands on the ground for
`DUTY` of the cycle, level, and there slides back at a steady -STRIDE_M / CYCLE_S in the figure's frame
(so it is still in the world) from 0.3 stride ahead of the hip to 0.3 behind; in swing it rises by
`LIFT_M` and comes forward on a cosine ease (the foot path of torchflow's procedural pedestrians,
torchflow/scene/builders/people.py). The hips ride highest at mid-stance and lowest in double support,
low enough that a stance leg never stretches past `KNEE_REACH` of its length; the thigh and knee angles
are the two-link inverse kinematics of that foot path, the ankle keeps the foot level. The arms swing
against the legs, the chest turns against them. `KEYS` CUBICSPLINE keys a cycle whose tangents are
one-sided derivatives, every heel strike and toe-off on a key. "stand": the rest pose, held.
"""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
CYCLE_S = 1.0
STRIDE_M = 1.15
"""The distance the figure covers in one gait cycle (two steps) when its feet do not slide."""
DUTY = 0.6
"""The fraction of the cycle each foot stands on the ground."""
KEYS = 40
"""Keys per cycle (every heel strike and toe-off on a key: KEYS * DUTY and KEYS / 2 are whole)."""
LIFT_M = 0.08
"""How high a swinging foot rises."""
THIGH_M, SHIN_M = 0.43, 0.40
KNEE_REACH = 0.97
"""The most of its length a stance leg stretches to."""

# name, parent, rest translation relative to the parent (glTF axes: +X left, +Y up, +Z front)
JOINTS = [
    ("hips", None, (0.0, 0.95, 0.0)),
    ("spine", "hips", (0.0, 0.12, 0.0)),
    ("chest", "spine", (0.0, 0.25, 0.0)),
    ("neck", "chest", (0.0, 0.16, 0.0)),
    ("head", "neck", (0.0, 0.08, 0.0)),
]
for side, x in (("L", 1.0), ("R", -1.0)):
    JOINTS += [
        (f"upper_arm.{side}", "chest", (0.19 * x, 0.12, 0.0)),
        (f"forearm.{side}", f"upper_arm.{side}", (0.0, -0.28, 0.0)),
        (f"hand.{side}", f"forearm.{side}", (0.0, -0.25, 0.0)),
        (f"thigh.{side}", "hips", (0.09 * x, -0.04, 0.0)),
        (f"shin.{side}", f"thigh.{side}", (0.0, -0.43, 0.0)),
        (f"foot.{side}", f"shin.{side}", (0.0, -0.40, 0.0)),
    ]
INDEX = {name: k for k, (name, _, _) in enumerate(JOINTS)}
COLOURS = {  # linear RGBA base colours
    "skin": (0.75, 0.5, 0.38, 1.0),
    "shirt": (0.12, 0.25, 0.6, 1.0),
    "trousers": (0.08, 0.08, 0.12, 1.0),
    "shoes": (0.03, 0.03, 0.03, 1.0),
}


def rest_positions() -> np.ndarray:
    """(J, 3) rest position of every joint in the figure's frame."""
    out = np.zeros((len(JOINTS), 3))
    for k, (_, parent, offset) in enumerate(JOINTS):
        out[k] = np.asarray(offset) + (out[INDEX[parent]] if parent else 0.0)
    return out


class Part:
    """Vertices, triangles and (joint, weight) influences of one material's geometry."""

    def __init__(self):
        self.verts, self.faces, self.joints, self.weights = [], [], [], []

    def add(self, verts, faces, influences):
        """Append vertices (N, 3), faces (M, 3) into them and one [(joint, weight), ...] per vertex."""
        base = len(self.verts)
        self.verts += [tuple(v) for v in verts]
        self.faces += [tuple(base + i for i in f) for f in faces]
        for influence in influences:
            joints = [INDEX[name] for name, _ in influence] + [0] * (4 - len(influence))
            weights = [w for _, w in influence] + [0.0] * (4 - len(influence))
            self.joints.append(joints)
            self.weights.append(weights)


def tube(part: Part, start, end, radii, joint: str, parent: str | None, sides: int = 8, rings=None):
    """A closed tube from `start` to `end` through rings of `radii` (x half-width, z half-width); the
    first ring weighted half to `parent` (when given), the rest to `joint`, unless `rings` gives every
    ring's [(joint, weight), ...]."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    if rings is None:
        rings = [
            [(joint, 0.5), (parent, 0.5)] if r == 0 and parent else [(joint, 1.0)] for r in range(len(radii))
        ]
    verts, influences, faces = [], [], []
    for r, (radius_x, radius_z) in enumerate(radii):
        centre = start + (end - start) * r / (len(radii) - 1)
        for s in range(sides):
            angle = 2 * math.pi * s / sides
            verts.append(centre + np.array([radius_x * math.cos(angle), 0.0, radius_z * math.sin(angle)]))
            influences.append(rings[r])
    rings = len(radii)
    for r in range(rings - 1):
        for s in range(sides):
            a, b = r * sides + s, r * sides + (s + 1) % sides
            c, d = a + sides, b + sides
            up = end[1] >= start[1]
            faces += [(a, c, b), (b, c, d)] if up else [(a, b, c), (b, d, c)]
    ends = [start, end]
    for k, ring in enumerate((0, rings - 1)):  # caps
        verts.append(ends[k])
        influences.append(influences[ring * sides])
        centre = len(verts) - 1
        for s in range(sides):
            a, b = ring * sides + s, ring * sides + (s + 1) % sides
            bottom = (k == 0) == (end[1] >= start[1])
            faces.append((centre, a, b) if bottom else (centre, b, a))
    part.add(verts, faces, influences)


def box(part: Part, low, high, joint: str):
    """An axis-aligned box, outward faces, bound to `joint`."""
    (x0, y0, z0), (x1, y1, z1) = low, high
    verts = [(x, y, z) for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)]
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    faces = [f for a, b, c, d in quads for f in ((a, b, c), (a, c, d))]
    part.add(verts, faces, [[(joint, 1.0)]] * 8)


def sphere(part: Part, centre, radius: float, joint: str, rows: int = 6, sides: int = 10):
    verts = [np.asarray(centre) + (0.0, radius, 0.0)]
    for r in range(1, rows):
        theta = math.pi * r / rows
        for s in range(sides):
            phi = 2 * math.pi * s / sides
            direction = (math.sin(theta) * math.cos(phi), math.cos(theta), math.sin(theta) * math.sin(phi))
            verts.append(np.asarray(centre) + radius * np.array(direction))
    verts.append(np.asarray(centre) - (0.0, radius, 0.0))
    faces, last = [], len(verts) - 1
    for s in range(sides):
        t = (s + 1) % sides
        faces.append((0, 1 + t, 1 + s))
        faces.append((last, 1 + (rows - 2) * sides + s, 1 + (rows - 2) * sides + t))
    for r in range(rows - 2):
        for s in range(sides):
            t = (s + 1) % sides
            a, b, c, d = (
                1 + r * sides + s,
                1 + r * sides + t,
                1 + (r + 1) * sides + s,
                1 + (r + 1) * sides + t,
            )
            faces += [(a, b, c), (b, d, c)]
    part.add(verts, faces, [[(joint, 1.0)]] * len(verts))


def round_(radii) -> list[tuple[float, float]]:
    return [(r, r) for r in radii]


def figure() -> dict[str, Part]:
    p = rest_positions()
    parts = {name: Part() for name in COLOURS}
    hips, spine, chest = [("hips", 1.0)], [("hips", 0.5), ("spine", 0.5)], [("spine", 0.5), ("chest", 0.5)]
    torso = [hips, spine, chest, [("chest", 1.0)], [("chest", 1.0)]]
    radii = [(0.16, 0.1), (0.15, 0.09), (0.17, 0.1), (0.18, 0.11), (0.14, 0.09)]
    tube(parts["shirt"], (0.0, 0.9, 0.0), (0.0, 1.5, 0.0), radii, "chest", None, 10, torso)
    neck = [(0.05, 0.05)] * 2
    tube(parts["skin"], (0.0, 1.48, 0.0), p[INDEX["head"]] + (0.0, 0.02, 0.0), neck, "neck", "chest", 8)
    sphere(parts["skin"], p[INDEX["head"]] + (0.0, 0.09, 0.0), 0.105, "head")
    box(
        parts["skin"], p[INDEX["head"]] + (-0.015, 0.07, 0.09), p[INDEX["head"]] + (0.015, 0.1, 0.125), "head"
    )
    for side in ("L", "R"):
        shoulder, elbow, wrist = (p[INDEX[f"{j}.{side}"]] for j in ("upper_arm", "forearm", "hand"))
        tube(parts["shirt"], shoulder, elbow, round_([0.05, 0.045, 0.042]), f"upper_arm.{side}", "chest")
        tube(
            parts["shirt"],
            elbow,
            wrist,
            round_([0.042, 0.038, 0.033]),
            f"forearm.{side}",
            f"upper_arm.{side}",
        )
        box(parts["skin"], wrist - (0.02, 0.09, 0.035), wrist + (0.02, 0.0, 0.035), f"hand.{side}")
        hip, knee, ankle = (p[INDEX[f"{j}.{side}"]] for j in ("thigh", "shin", "foot"))
        tube(
            parts["trousers"],
            hip + (0.0, 0.04, 0.0),
            knee,
            round_([0.08, 0.07, 0.055]),
            f"thigh.{side}",
            "hips",
        )
        tube(parts["trousers"], knee, ankle, round_([0.055, 0.048, 0.04]), f"shin.{side}", f"thigh.{side}")
        box(parts["shoes"], ankle + (-0.045, -0.08, -0.05), ankle + (0.045, 0.0, 0.19), f"foot.{side}")
    return parts


def about_x(degrees: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions (x, y, z, w) of rotations by `degrees` about +X."""
    half = np.radians(degrees) / 2
    return np.stack([np.sin(half), 0 * half, 0 * half, np.cos(half)], 1)


def about_y(degrees: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions (x, y, z, w) of rotations by `degrees` about +Y."""
    half = np.radians(degrees) / 2
    return np.stack([0 * half, np.sin(half), 0 * half, np.cos(half)], 1)


def foot_path(phase: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(forward, lift) of a leg's ankle, metres, at each phase of a leg whose heel strikes at phase 0:
    forward of the hip in the figure's frame, and above its height when the sole is on the ground."""
    phase = np.mod(phase, 1.0)
    swing = np.clip((phase - DUTY) / (1 - DUTY), 0.0, 1.0)
    swinging = STRIDE_M * DUTY * (-0.5 + (1 - np.cos(np.pi * swing)) / 2)
    forward = np.where(phase < DUTY, STRIDE_M * (DUTY / 2 - phase), swinging)
    return forward, np.where(phase < DUTY, 0.0, LIFT_M * np.sin(np.pi * swing))


def hip_height(phase: np.ndarray) -> np.ndarray:
    """Height of the hip joints above the ankles' standing height at each phase: highest (0.96 of the
    straight leg) at mid-stance, lowest in double support, as low as every stance foot needs to be
    reached with at most `KNEE_REACH` of the leg (a knee never straight, where its angle changes fastest)."""
    leg, fine = THIGH_M + SHIN_M, np.linspace(0.0, 1.0, 401)
    shape = (1 - np.cos(4 * np.pi * (fine - DUTY / 2))) / 2
    need = np.zeros_like(fine)
    for offset in (0.0, 0.5):
        forward, _ = foot_path(fine - offset)
        stance = (np.mod(fine - offset, 1.0) < DUTY) & (shape > 1e-3)
        allowed = np.sqrt(np.clip((KNEE_REACH * leg) ** 2 - forward**2, 0.0, None))
        need = np.where(stance, np.maximum(need, (0.96 * leg - allowed) / np.maximum(shape, 1e-3)), need)
    bob = max(float(need.max()), 0.0)
    return 0.96 * leg - bob * (1 - np.cos(4 * np.pi * (phase - DUTY / 2))) / 2


def two_link(forward: np.ndarray, down: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(thigh angle forward of straight down, knee bend) in degrees of a leg reaching its ankle at
    (`forward`, `down`) from the hip."""
    distance = np.hypot(forward, down)
    inner = np.arccos((THIGH_M**2 + distance**2 - SHIN_M**2) / (2 * THIGH_M * distance))
    knee = np.arccos((THIGH_M**2 + SHIN_M**2 - distance**2) / (2 * THIGH_M * SHIN_M))
    return np.degrees(np.arctan2(forward, down) + inner), np.degrees(np.pi - knee)


def walk_pose(phase: np.ndarray) -> list[tuple[str, str, np.ndarray]]:
    """(joint, path, (N, C) values) of the walk at each phase (the left heel strikes at 0).

    A rotation about +X by a positive angle swings a hanging limb's end backwards (towards -Z)."""
    rest = rest_positions()
    hips = hip_height(phase)  # the hip joints' height above the standing ankles
    ankle_y = rest[INDEX["foot.L"], 1]
    hips_y = ankle_y + hips + (rest[INDEX["hips"], 1] - rest[INDEX["thigh.L"], 1])
    channels = [("hips", "translation", np.stack([0 * phase, hips_y, 0 * phase], 1))]
    for side, offset in (("L", 0.0), ("R", 0.5)):
        forward, lift = foot_path(phase - offset)
        thigh, knee = two_link(forward, hips - lift)
        back = np.cos(2 * np.pi * (phase - offset))  # 1 at this side's heel strike: this arm back
        channels += [
            (f"thigh.{side}", "rotation", about_x(-thigh)),
            (f"shin.{side}", "rotation", about_x(knee)),
            (f"foot.{side}", "rotation", about_x(thigh - knee)),  # the foot kept level
            (f"upper_arm.{side}", "rotation", about_x(20.0 * back)),
            (f"forearm.{side}", "rotation", about_x(-12.0 - 8.0 * np.maximum(0.0, -back))),
        ]
    channels.append(("chest", "rotation", about_y(6.0 * np.cos(2 * np.pi * phase))))
    return channels


def walk() -> list[tuple[str, str, np.ndarray]]:
    """(joint, path, (KEYS + 1, 3, C) in-tangent, value, out-tangent at the keys `walk_times()`) of the
    walk cycle, CUBICSPLINE: the tangents one-sided derivatives, so that a foot's heel strike and
    toe-off (on keys) stay sharp and the smooth stretches between are followed to O(step^4)."""
    phase, step = walk_times() / CYCLE_S, 1e-6
    before, now, after = walk_pose(phase - step), walk_pose(phase), walk_pose(phase + step)
    channels = []
    for (joint, path, value), (_, _, low), (_, _, high) in zip(now, before, after, strict=True):
        tangents = (value - low) / (step * CYCLE_S), (high - value) / (step * CYCLE_S)
        channels.append((joint, path, np.stack([tangents[0], value, tangents[1]], 1)))
    return channels


def walk_times() -> np.ndarray:
    return np.arange(KEYS + 1) * (CYCLE_S / KEYS)


class Blob:
    """The binary chunk: arrays appended 4-byte aligned, each a bufferView and an accessor."""

    def __init__(self):
        self.data, self.views, self.accessors = bytearray(), [], []

    def add(
        self, array: np.ndarray, component: int, kind: str, target: int | None = None, bounds=False
    ) -> int:
        raw = array.tobytes()
        view = {"buffer": 0, "byteOffset": len(self.data), "byteLength": len(raw)}
        if target is not None:
            view["target"] = target
        self.views.append(view)
        self.data += raw + b"\0" * (-len(raw) % 4)
        accessor = {"bufferView": len(self.views) - 1, "componentType": component, "count": len(array),
                    "type": kind}  # fmt: skip
        if bounds:
            flat = array.reshape(len(array), -1)
            accessor["min"] = [float(v) for v in flat.min(axis=0)]
            accessor["max"] = [float(v) for v in flat.max(axis=0)]
        self.accessors.append(accessor)
        return len(self.accessors) - 1


def glb(header: dict, binary: bytes) -> bytes:
    """A GLB file: 12-byte header, the JSON chunk (space-padded), the BIN chunk (zero-padded)."""
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    binary = bytes(binary) + b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(text) + 8 + len(binary)
    return (
        struct.pack("<4sII", b"glTF", 2, total)
        + struct.pack("<II", len(text), 0x4E4F534A)
        + text
        + struct.pack("<II", len(binary), 0x004E4942)
        + binary
    )


def walker() -> bytes:
    blob = Blob()
    primitives, materials = [], []
    for name, part in figure().items():
        attributes = {
            "POSITION": blob.add(np.asarray(part.verts, "<f4"), 5126, "VEC3", 34962, bounds=True),
            "JOINTS_0": blob.add(np.asarray(part.joints, "<u1"), 5121, "VEC4", 34962),
            "WEIGHTS_0": blob.add(np.asarray(part.weights, "<f4"), 5126, "VEC4", 34962),
        }
        indices = blob.add(np.asarray(part.faces, "<u2").reshape(-1), 5123, "SCALAR", 34963)
        primitives.append({"attributes": attributes, "indices": indices, "material": len(materials)})
        materials.append({"name": name, "pbrMetallicRoughness": {"baseColorFactor": list(COLOURS[name]),
                                                                 "metallicFactor": 0.0}})  # fmt: skip
    rest = rest_positions()
    inverse_bind = np.tile(np.eye(4), (len(JOINTS), 1, 1))
    inverse_bind[:, :3, 3] = -rest
    ibm = blob.add(inverse_bind.transpose(0, 2, 1).reshape(-1, 16).astype("<f4"), 5126, "MAT4")
    nodes = []
    for name, _, offset in JOINTS:
        children = [k for k, (_, p, _) in enumerate(JOINTS) if p == name]
        node = {"name": name, "translation": list(offset)}
        if children:
            node["children"] = children
        nodes.append(node)
    nodes.append({"name": "body", "mesh": 0, "skin": 0})
    times = blob.add(walk_times().astype("<f4"), 5126, "SCALAR", bounds=True)
    samplers, channels = [], []
    for joint, path, values in walk():
        kind = "VEC4" if values.shape[-1] == 4 else "VEC3"
        output = blob.add(values.reshape(-1, values.shape[-1]).astype("<f4"), 5126, kind)
        samplers.append({"input": times, "output": output, "interpolation": "CUBICSPLINE"})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": INDEX[joint], "path": path}})
    still = blob.add(np.array([0.0, 1.0], "<f4"), 5126, "SCALAR", bounds=True)
    standing = blob.add(np.array([rest[0], rest[0]], "<f4"), 5126, "VEC3")
    header = {
        "asset": {"version": "2.0", "generator": "torchflow scenes/assets/make_walker.py"},
        "scene": 0,
        "scenes": [{"nodes": [INDEX["hips"], len(JOINTS)]}],
        "nodes": nodes,
        "meshes": [{"name": "walker", "primitives": primitives}],
        "materials": materials,
        "skins": [{"joints": list(range(len(JOINTS))), "inverseBindMatrices": ibm, "skeleton": 0}],
        "animations": [
            {"name": "walk", "samplers": samplers, "channels": channels},
            {
                "name": "stand",
                "samplers": [{"input": still, "output": standing, "interpolation": "STEP"}],
                "channels": [{"sampler": 0, "target": {"node": INDEX["hips"], "path": "translation"}}],
            },
        ],
        "accessors": blob.accessors,
        "bufferViews": blob.views,
        "buffers": [{"byteLength": len(blob.data)}],
    }
    return glb(header, blob.data)


if __name__ == "__main__":
    data = walker()
    (HERE / "walker.glb").write_bytes(data)
    print(f"wrote {HERE / 'walker.glb'} ({len(data)} bytes)")
