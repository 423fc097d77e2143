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

Animations: "walk", one gait cycle of `CYCLE_S` seconds (two steps) keyed every `CYCLE_S / 16` s
(LINEAR): legs swing +-20 degrees, the knee bending in the swing phase and the feet level, arms
swing opposite, the hips bob and turn; in place (a scene moves the figure at `STRIDE_M / CYCLE_S` m/s
for feet that do not slide). "stand": the rest pose, held.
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


def about_x(degrees: float) -> tuple[float, float, float, float]:
    half = math.radians(degrees) / 2
    return (math.sin(half), 0.0, 0.0, math.cos(half))


def about_y(degrees: float) -> tuple[float, float, float, float]:
    half = math.radians(degrees) / 2
    return (0.0, math.sin(half), 0.0, math.cos(half))


def walk() -> list[tuple[str, str, np.ndarray]]:
    """(joint, path, (17, C) values at the keys `walk_times()`) of the walk cycle.

    A rotation about +X by a positive angle swings a hanging limb's end backwards (towards -Z)."""
    phases = 2 * math.pi * walk_times() / CYCLE_S
    channels = []
    for side, sign in (("L", 1.0), ("R", -1.0)):
        swing = [sign * math.sin(f) for f in phases]  # > 0: this leg forward
        knee = [5.0 + 45.0 * max(0.0, sign * math.cos(f)) ** 2 for f in phases]
        channels += [
            (f"thigh.{side}", "rotation", np.array([about_x(-20.0 * s) for s in swing])),
            (f"shin.{side}", "rotation", np.array([about_x(k) for k in knee])),
            (
                f"foot.{side}",
                "rotation",
                np.array([about_x(20.0 * s - k) for s, k in zip(swing, knee, strict=True)]),
            ),
            (f"upper_arm.{side}", "rotation", np.array([about_x(20.0 * s) for s in swing])),
            (f"forearm.{side}", "rotation", np.array([about_x(-12.0 - 8.0 * max(0.0, -s)) for s in swing])),
        ]
    hips_y = [0.93 + 0.02 * math.cos(2 * f) for f in phases]
    channels += [
        ("hips", "translation", np.array([(0.0, y, 0.0) for y in hips_y])),
        ("hips", "rotation", np.array([about_y(-6.0 * math.sin(f)) for f in phases])),
        ("chest", "rotation", np.array([about_y(9.0 * math.sin(f)) for f in phases])),
    ]
    return channels


def walk_times() -> np.ndarray:
    return np.arange(17) * (CYCLE_S / 16)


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
        kind = "VEC4" if values.shape[1] == 4 else "VEC3"
        samplers.append({"input": times, "output": blob.add(values.astype("<f4"), 5126, kind)})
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
