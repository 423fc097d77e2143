"""Skins and animations of glTF / GLB files, as one `Skin` over the mesh that `load_mesh` reads.

`load_rig(path)` reads a file's node hierarchy (each node's TRS or matrix), its skins (joints,
inverseBindMatrices), the JOINTS_0 / WEIGHTS_0 of its skinned primitives and its animations (samplers
with LINEAR, STEP or CUBICSPLINE interpolation of translation, rotation and scale) into a `GltfRig`;
`GltfRig.skin(animation)` makes the `Skin` that plays one animation.

Every node of the file is a joint of the skin, so that rigid geometry under an animated node moves with
it; every piece of geometry is bound to its own "binding" joints (children of the nodes it hangs on,
with identity TRS), whose inverse bind matrices also undo the node transform trimesh applied to it
(glTF ignores a skinned mesh node's transform: only its joints place it).

Vertex order: the mesh torchflow renders is trimesh's (`mesh_pieces`, concatenated in order); each of
its pieces is matched to the glTF primitive with exactly the same positions and triangles (read here
from the accessors) under the same node transform, so JOINTS_0 / WEIGHTS_0 are known to be in the
rendered vertex order; a piece with no such primitive is an error, never a silently wrong skin.

Axes: the skeleton lives in glTF's axes, placed in torchflow's by `WORLD_T_GLTF` (the skin's
`object_T_skeleton`, times a scene file's placement of the mesh).
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from torchflow.errors import UserError
from torchflow.scene.loading.gltf_accessors import GltfFile, read_gltf
from torchflow.scene.loading.mesh_files import WORLD_T_GLTF, mesh_pieces
from torchflow.scene.skinning import INTERPOLATIONS, PATHS, WEIGHT_SUM_TOLERANCE, Channel, Skin

__all__ = ["GltfRig", "load_rig", "matrix_trs"]


@dataclass(frozen=True)
class GltfRig:
    """The joints, bindings and animations of a glTF file, over the vertices of its `load_mesh` mesh.

    Attributes:
        path: the file.
        parents, translation, rotation, scale, inverse_bind: per joint (the file's nodes first, in its
            order, then the binding joints), as `Skin` takes them.
        joints, weights: (V, 4) influences of every vertex of the file's mesh.
        animations: {name: channels} in the file's order (an unnamed animation is "animation <k>").
    """

    path: Path
    parents: torch.Tensor
    translation: torch.Tensor
    rotation: torch.Tensor
    scale: torch.Tensor
    inverse_bind: torch.Tensor
    joints: torch.Tensor
    weights: torch.Tensor
    animations: dict

    def skin(
        self,
        animation: str | None = None,
        *,
        speed: float = 1.0,
        offset_s: float = 0.0,
        loop: bool = True,
        object_T_mesh: torch.Tensor | None = None,
    ) -> Skin:
        """The `Skin` playing `animation` (None: the file's first, or the rest pose if it has none).

        Args:
            animation: an animation's name.
            speed, offset_s, loop: `Skin`'s (glTF time = scene time * speed + offset_s).
            object_T_mesh: (4, 4) where the mesh (as `load_mesh` reads it) is placed in the object frame.

        Raises:
            UserError: no animation of that name (the message lists the file's animations).
        """
        if animation is None:
            channels = next(iter(self.animations.values()), ())
        elif animation in self.animations:
            channels = self.animations[animation]
        else:
            known = ", ".join(repr(name) for name in self.animations) or "none"
            raise UserError(
                f"mesh file {str(self.path)!r}: no animation {animation!r}; its animations: {known}"
            )
        placement = WORLD_T_GLTF if object_T_mesh is None else object_T_mesh.to(torch.float64) @ WORLD_T_GLTF
        return Skin(
            self.parents,
            self.translation,
            self.rotation,
            self.scale,
            self.inverse_bind,
            self.joints,
            self.weights,
            channels,
            speed=speed,
            offset_s=offset_s,
            loop=loop,
            name=f"mesh file {str(self.path)!r}",
            object_T_skeleton=placement,
        )


def matrix_trs(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(translation (3,), unit quaternion (x, y, z, w), scale (3,)) of a (4, 4) matrix T @ R @ S (a
    mirror is a negative x scale)."""
    linear = matrix[:3, :3]
    scale = np.linalg.norm(linear, axis=0)
    if np.linalg.det(linear) < 0:
        scale[0] = -scale[0]
    rotation = linear / scale
    return matrix[:3, 3].copy(), _quaternion(rotation), scale


def _quaternion(r: np.ndarray) -> np.ndarray:
    """The unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method: largest component first)."""
    trace = np.trace(r)
    candidates = [trace, r[0, 0], r[1, 1], r[2, 2]]
    k = int(np.argmax(candidates))
    if k == 0:
        w = math.sqrt(max(1.0 + trace, 0.0)) / 2
        q = [(r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w), (r[1, 0] - r[0, 1]) / (4 * w), w]
    else:
        i, j, m = k - 1, k % 3, (k + 1) % 3
        s = math.sqrt(max(1.0 + r[i, i] - r[j, j] - r[m, m], 0.0)) * 2
        q = [0.0, 0.0, 0.0, (r[m, j] - r[j, m]) / s]
        q[i], q[j], q[m] = s / 4, (r[j, i] + r[i, j]) / s, (r[m, i] + r[i, m]) / s
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def _trs_matrix(translation, rotation, scale) -> np.ndarray:
    x, y, z, w = np.asarray(rotation) / np.linalg.norm(rotation)
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    m = np.eye(4)
    m[:3, :3] = r * np.asarray(scale)[None, :]
    m[:3, 3] = translation
    return m


def _numbers(gltf: GltfFile, value, size: int, where: str) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64) if isinstance(value, list) else None
    if array is None or array.shape != (size,) or not np.isfinite(array).all():
        raise gltf.error(where, f"expected {size} finite numbers, got {value!r}")
    return array


def _hierarchy(gltf: GltfFile):
    """(parents (N,), translation (N, 3), rotation (N, 4), scale (N, 3), rest globals (N, 4, 4)) of the
    file's nodes, in glTF's axes."""
    nodes = gltf.header.get("nodes", [])
    parents = np.full(len(nodes), -1, dtype=np.int64)
    trs = []
    for i, node in enumerate(nodes):
        for c in node.get("children", []):
            if isinstance(c, bool) or not isinstance(c, int) or not 0 <= c < len(nodes) or parents[c] >= 0:
                raise gltf.error(f"nodes[{i}].children", f"child {c!r} is not a node without another parent")
            parents[c] = i
        if "matrix" in node:
            matrix = _numbers(gltf, node["matrix"], 16, f"nodes[{i}].matrix").reshape(4, 4).T  # column-major
            trs.append(matrix_trs(matrix))
        else:
            trs.append(
                (
                    _numbers(gltf, node.get("translation", [0.0, 0.0, 0.0]), 3, f"nodes[{i}].translation"),
                    _numbers(gltf, node.get("rotation", [0.0, 0.0, 0.0, 1.0]), 4, f"nodes[{i}].rotation"),
                    _numbers(gltf, node.get("scale", [1.0, 1.0, 1.0]), 3, f"nodes[{i}].scale"),
                )
            )
    local = [_trs_matrix(*entry) for entry in trs]
    rest = [None] * len(nodes)

    def world(i, seen=()):
        if i in seen:
            raise gltf.error(f"nodes[{i}].children", "the node hierarchy has a cycle")
        if rest[i] is None:
            rest[i] = local[i] if parents[i] < 0 else world(int(parents[i]), (*seen, i)) @ local[i]
        return rest[i]

    for i in range(len(nodes)):
        world(i)
    columns = [np.array([entry[k] for entry in trs]).reshape(len(nodes), -1) for k in range(3)]
    return parents, *columns, np.array(rest).reshape(len(nodes), 4, 4)


def _primitives(gltf: GltfFile):
    """[(node, mesh, primitive, "meshes[m].primitives[p]")] for every node with a mesh."""
    out = []
    for i, node in enumerate(gltf.header.get("nodes", [])):
        if "mesh" not in node:
            continue
        mesh = gltf.entry("meshes", node["mesh"], f"nodes[{i}].mesh")
        for p, primitive in enumerate(mesh.get("primitives", [])):
            out.append((i, node["mesh"], primitive, f"meshes[{node['mesh']}].primitives[{p}]"))
    return out


def _matches(gltf: GltfFile, entry, piece, rest: np.ndarray) -> bool:
    """Whether trimesh's `piece` is exactly the primitive `entry`: positions, triangles, node transform."""
    node, _, primitive, where = entry
    if primitive.get("mode", 4) != 4 or "POSITION" not in primitive.get("attributes", {}):
        return False
    positions = gltf.accessor(primitive["attributes"]["POSITION"], f"{where}.attributes.POSITION")
    if positions.shape != tuple(piece.verts.shape) or not np.array_equal(positions, piece.verts.numpy()):
        return False
    if "indices" in primitive:
        corners = gltf.accessor(primitive["indices"], f"{where}.indices").reshape(-1)
    else:
        corners = np.arange(positions.shape[0])
    if corners.size != piece.faces.numel() or not np.array_equal(corners, piece.faces.numpy().reshape(-1)):
        return False
    placed = WORLD_T_GLTF.numpy() @ rest[node]
    return bool(np.allclose(placed, piece.object_T_node.numpy(), rtol=1e-9, atol=1e-9 * np.abs(placed).max()))


def _influences(gltf: GltfFile, primitive: dict, where: str, num_joints: int):
    """(V, 4) joints and (V, 4) weights (divided by their sums) of a skinned primitive, checked."""
    attributes = primitive["attributes"]
    for key in ("JOINTS_1", "WEIGHTS_1"):
        if key in attributes:
            raise gltf.error(f"{where}.attributes.{key}", "more than 4 influences a vertex are not read")
    if "WEIGHTS_0" not in attributes:
        raise gltf.error(f"{where}.attributes", "a skinned mesh without WEIGHTS_0 (a skin needs weights)")
    if "JOINTS_0" not in attributes:
        raise gltf.error(f"{where}.attributes", "a skinned mesh without JOINTS_0")
    joints = gltf.accessor(attributes["JOINTS_0"], f"{where}.attributes.JOINTS_0")
    weights = gltf.accessor(attributes["WEIGHTS_0"], f"{where}.attributes.WEIGHTS_0")
    key = f"{where}.attributes.WEIGHTS_0"
    if joints.shape[1] != 4 or weights.shape[1] != 4 or joints.dtype.kind != "i":
        raise gltf.error(f"{where}.attributes", "JOINTS_0 must be integer VEC4 and WEIGHTS_0 VEC4")
    bad = (joints < 0) | (joints >= num_joints)
    if bad.any():
        v, k = np.argwhere(bad)[0]
        raise gltf.error(
            f"{where}.attributes.JOINTS_0",
            f"vertex {v} names joint {joints[v, k]}, out of range: the skin has {num_joints} joints",
        )
    if not np.isfinite(weights).all() or (weights < 0).any():
        raise gltf.error(key, "weights must be finite and >= 0")
    total = weights.sum(axis=1, keepdims=True)
    if (total <= 0).any():
        raise gltf.error(key, f"vertex {int(np.argmax(total[:, 0] <= 0))} has weights that are all 0")
    off = int((np.abs(total - 1) > WEIGHT_SUM_TOLERANCE).sum())
    if off:
        warnings.warn(
            f"mesh file {str(gltf.path)!r}: {key}: the weights of {off} of {len(total)} vertices do not "
            f"sum to 1 (within {WEIGHT_SUM_TOLERANCE}); they are divided by their sums",
            UserWarning,
            stacklevel=4,
        )
    return joints, weights / total


def _bindings(gltf: GltfFile, rest: np.ndarray):
    """Binding joints and the (V, 4) joints and weights of every vertex of the mesh `load_mesh` reads."""
    pieces = mesh_pieces(gltf.path)
    entries, used = _primitives(gltf), set()
    binding_nodes, binding_ibm, keys = [], [], {}
    all_joints, all_weights = [], []

    def bind(node: int, ibm: np.ndarray) -> int:
        key = (node, ibm.tobytes())
        if key not in keys:
            keys[key] = len(binding_nodes)
            binding_nodes.append(node)
            binding_ibm.append(ibm)
        return keys[key]

    for piece in pieces:
        k = next((k for k, e in enumerate(entries) if k not in used and _matches(gltf, e, piece, rest)), None)
        if k is None:
            raise gltf.error(
                f"node {piece.node!r}",
                "trimesh read its triangles in another vertex order than the file's accessors (or from a "
                "triangle strip or fan); a skinned or animated file needs plain indexed triangles",
            )
        used.add(k)
        node, _, primitive, where = entries[k]
        node_T_object = np.linalg.inv(rest[node])  # undoes the node transform trimesh applied
        count = piece.verts.shape[0]
        if "skin" not in gltf.header["nodes"][node]:
            all_joints.append(np.full((count, 4), bind(node, node_T_object)))
            all_weights.append(np.tile([1.0, 0.0, 0.0, 0.0], (count, 1)))
            continue
        s = gltf.header["nodes"][node]["skin"]
        skin = gltf.entry("skins", s, f"nodes[{node}].skin")
        joint_nodes = skin.get("joints", [])
        for j, joint in enumerate(joint_nodes):
            gltf.entry("nodes", joint, f"skins[{s}].joints[{j}]")
        if "inverseBindMatrices" in skin:
            flat = gltf.accessor(skin["inverseBindMatrices"], f"skins[{s}].inverseBindMatrices")
            if flat.shape != (len(joint_nodes), 16):
                raise gltf.error(f"skins[{s}].inverseBindMatrices", f"expected {len(joint_nodes)} MAT4")
            ibm = flat.reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major
        else:
            ibm = np.tile(np.eye(4), (len(joint_nodes), 1, 1))
        joints, weights = _influences(gltf, primitive, where, len(joint_nodes))
        table = np.array([bind(joint_nodes[j], ibm[j] @ node_T_object) for j in range(len(joint_nodes))])
        all_joints.append(table[joints])
        all_weights.append(weights)
    return binding_nodes, np.array(binding_ibm), np.concatenate(all_joints), np.concatenate(all_weights)


def _animations(gltf: GltfFile) -> dict:
    """{name: (Channel, ...)} of the file's animations, each sampler checked."""
    animations = {}
    for a, animation in enumerate(gltf.header.get("animations", [])):
        name = animation.get("name") or f"animation {a}"
        channels = []
        for c, channel in enumerate(animation.get("channels", [])):
            where = f"animations[{a}].channels[{c}]"
            target = channel.get("target", {})
            if "node" not in target:
                continue  # glTF: a channel without a target node is ignored
            path = target.get("path")
            if path not in PATHS:
                raise gltf.error(
                    f"{where}.target.path", f"animates {path!r}; only {', '.join(PATHS)} are read"
                )
            node = target["node"]
            gltf.entry("nodes", node, f"{where}.target.node")
            sampler_index = channel.get("sampler")
            samplers = animation.get("samplers", [])
            if isinstance(sampler_index, bool) or not isinstance(sampler_index, int):
                raise gltf.error(f"{where}.sampler", f"expected a sampler index, got {sampler_index!r}")
            if not 0 <= sampler_index < len(samplers):
                raise gltf.error(
                    f"{where}.sampler", f"no sampler {sampler_index}: the animation has {len(samplers)}"
                )
            sampler_where = f"animations[{a}].samplers[{sampler_index}]"
            channels.append(_channel(gltf, samplers[sampler_index], node, path, sampler_where))
        if name in animations:
            name = f"{name} ({a})"
        animations[name] = tuple(channels)
    return animations


def _channel(gltf: GltfFile, sampler: dict, node: int, path: str, where: str) -> Channel:
    interpolation = sampler.get("interpolation", "LINEAR")
    if interpolation not in INTERPOLATIONS:
        raise gltf.error(f"{where}.interpolation", f"expected one of {INTERPOLATIONS}, got {interpolation!r}")
    times = gltf.accessor(sampler.get("input"), f"{where}.input")
    if times.shape[1:] != (1,) or times.shape[0] < 1 or not np.isfinite(times).all():
        raise gltf.error(f"{where}.input", "expected K >= 1 finite SCALAR key times")
    times = times[:, 0]
    if (np.diff(times) <= 0).any():
        raise gltf.error(f"{where}.input", f"key times must be strictly increasing, got {times.tolist()}")
    values = gltf.accessor(sampler.get("output"), f"{where}.output")
    size, keys = PATHS[path], times.shape[0]
    rows = 3 * keys if interpolation == "CUBICSPLINE" else keys
    if values.shape != (rows, size) or not np.isfinite(values).all():
        raise gltf.error(
            f"{where}.output", f"expected {rows} finite {path} values of {size}, got {values.shape}"
        )
    if interpolation == "CUBICSPLINE":
        values = values.reshape(keys, 3, size)
    return Channel(node, path, torch.from_numpy(times), torch.from_numpy(values), interpolation)


def load_rig(path: str | os.PathLike) -> GltfRig | None:
    """The skins and animations of a glTF / GLB file, or None when it has neither.

    Raises:
        UserError: (naming the file and the JSON key) a joint index out of range, a skinned mesh
            without WEIGHTS_0 or JOINTS_0, weights that are negative, NaN or all 0 for a vertex, key
            times not strictly increasing, morph-target animation, or geometry whose vertex order
            cannot be matched to the file's accessors. Weights that do not sum to 1 are divided by
            their sums, with a `UserWarning`.
    """
    gltf = read_gltf(path)
    if not gltf.header.get("skins") and not gltf.header.get("animations"):
        return None
    parents, translation, rotation, scale, rest = _hierarchy(gltf)
    binding_nodes, binding_ibm, joints, weights = _bindings(gltf, rest)
    num_nodes, num_bindings = len(parents), len(binding_nodes)
    identity = np.tile(np.eye(4), (num_nodes, 1, 1))
    return GltfRig(
        Path(path),
        torch.from_numpy(np.concatenate([parents, np.asarray(binding_nodes, dtype=np.int64)])),
        torch.from_numpy(np.concatenate([translation, np.zeros((num_bindings, 3))])),
        torch.from_numpy(np.concatenate([rotation, np.tile([0.0, 0.0, 0.0, 1.0], (num_bindings, 1))])),
        torch.from_numpy(np.concatenate([scale, np.ones((num_bindings, 3))])),
        torch.from_numpy(np.concatenate([identity, binding_ibm.reshape(-1, 4, 4)])),
        torch.from_numpy(joints.astype(np.int64) + num_nodes),
        torch.from_numpy(weights),
        _animations(gltf),
    )
