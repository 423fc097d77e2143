"""Mesh files read with trimesh: their geometry, texture coordinates, vertex colours and materials.

`load_mesh(path)` reads a mesh file with its own materials (`mesh_materials`): every triangle geometry
of the file (a GLB's scene graph, with its node transforms) concatenated into one `Mesh`, each material
of the file a material id from `first_material` on with its `Texture` (image times colour factor, sRGB
decoded, wrapping as the file says), the file's texture coordinates mapped as the material says, and
per-vertex colours (linear RGB multipliers of the texture; glTF's COLOR_0 is linear, the 8-bit colours
of PLY and OBJ files are sRGB). `mesh_geometry(path)` reads the geometry alone, for a scene file's part
that gives its own `material`; `mesh_pieces(path)` gives each geometry in the file's own vertex order.

Axes: glTF's +Y up, +Z forward (the asset's front) and +X left become torchflow's +z up, +x forward and
+y left (`WORLD_T_GLTF`, applied to every glTF / GLB file's scene graph); other formats are read as
they are.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from torchflow.errors import MissingFileError, UserError
from torchflow.scene.classes import SemanticClass
from torchflow.scene.loading.mesh_materials import FileMaterial, gltf_materials, obj_materials
from torchflow.scene.loading.texture_images import srgb_to_linear
from torchflow.scene.mesh import Mesh

__all__ = [
    "FIRST_FILE_MATERIAL",
    "MESH_SUFFIXES",
    "TEXT_MESH_SUFFIXES",
    "GLTF_SUFFIXES",
    "WORLD_T_GLTF",
    "MeshFile",
    "MeshPiece",
    "load_mesh",
    "mesh_geometry",
    "mesh_pieces",
]

FIRST_FILE_MATERIAL = 100
"""The first material id `load_mesh` gives a file's materials: above those of `torchflow.scene.materials`."""
MESH_SUFFIXES = (".obj", ".ply", ".glb", ".gltf", ".stl", ".off")
TEXT_MESH_SUFFIXES = (".obj", ".off")
GLTF_SUFFIXES = (".glb", ".gltf")
WORLD_T_GLTF = torch.tensor(
    [[0.0, 0.0, 1.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]],
    dtype=torch.float64,
)
"""torchflow's axes from glTF's: (x, y, z) = (glTF z, glTF x, glTF y), a rotation (glTF +Z front -> +x)."""
_DEFAULT = FileMaterial("")  # a surface the file gives no material: white, as glTF's default material


@dataclass(frozen=True)
class MeshFile:
    """A mesh file with its materials.

    Attributes:
        path: the file.
        mesh: its triangles in the file's frame; face_material = `first_material` + k for the k-th of
            `material_names`; face_class STATIC; vertex_colour where the file has colours.
        textures: {material id: Texture} of those materials (for `Scene.textures`).
        material_names: the file's name of each material ("" where it has none).
        node_names: the name of every scene-graph node (or geometry) that holds triangles.
        face_node: (F,) int64 index into `node_names` of every face.
    """

    path: Path
    mesh: Mesh
    textures: dict
    material_names: tuple[str, ...]
    node_names: tuple[str, ...]
    face_node: torch.Tensor

    @property
    def next_material(self) -> int:
        """The first material id after this file's (`load_mesh`'s `first_material` for another file)."""
        return max(self.textures) + 1

    def faces_named(self, name: str) -> torch.Tensor:
        """(F,) bool: the faces of the material or node called `name` (none where no such name)."""
        ids = [int(m) for m, n in zip(sorted(self.textures), self.material_names, strict=True) if n == name]
        nodes = [k for k, n in enumerate(self.node_names) if n == name]
        return torch.isin(self.mesh.face_material, torch.tensor(ids, dtype=torch.int64)) | torch.isin(
            self.face_node, torch.tensor(nodes, dtype=torch.int64)
        )


def load_mesh(path: str | os.PathLike, *, first_material: int = FIRST_FILE_MATERIAL) -> MeshFile:
    """Read a mesh file (OBJ with its MTL, glTF / GLB, PLY, STL, OFF) with its own materials.

    Args:
        path: the file; the images and material libraries it names are found relative to it.
        first_material: the material id of the file's first material (int >= 0); give another file's
            `MeshFile.next_material` so that two files' materials do not share ids in one scene.

    Returns:
        The `MeshFile`; a surface the file gives no material is white (glTF's default material).

    Raises:
        FileNotFoundError: (a `UserError` too) the file, a material library or a texture image does not
            exist; the message names the mesh file and the missing one.
        UserError: a broken mesh, material library or image, or a texture on a surface without texture
            coordinates; the message names the mesh file (and the image).

    Example:
        >>> asset = load_mesh("scenes/assets/textured.glb")
        >>> scene = Scene(..., textures={**default_textures(1), **asset.textures})  # doctest: +SKIP
    """
    if isinstance(first_material, bool) or not isinstance(first_material, int) or first_material < 0:
        raise UserError(f"first_material must be an int >= 0, got {first_material!r}")
    file = Path(path)
    pieces = _read(file)[1]
    described = _describer(file)
    materials: dict[tuple, int] = {}
    textures, names, meshes, face_node = {}, [], [], []
    for node, geometry, pose, verts, faces, solid in pieces:
        key, material, uv, colour = described(geometry, verts.shape[0])
        if key not in materials:
            materials[key] = first_material + len(materials)
            textures[materials[key]] = material.texture(file)
            names.append(material.name)
        if material.image is not None and uv is None:
            raise UserError(
                f"mesh file {str(file)!r}: material {material.name!r} has a texture ({_image_name(material)})"
                f" but {node!r} has no texture coordinates"
            )
        uv = None if uv is None else material.mapped_uv(uv)
        ids = torch.full((faces.shape[0],), materials[key], dtype=torch.int64)
        other = torch.full_like(ids, int(SemanticClass.STATIC))
        meshes.append(Mesh(verts, faces, uv, ids, solid, other, colour).transformed(pose))
        face_node.append(torch.full((faces.shape[0],), len(face_node), dtype=torch.int64))
    mesh = Mesh.concatenate(meshes)
    return MeshFile(file, mesh, textures, tuple(names), tuple(p[0] for p in pieces), torch.cat(face_node))


def mesh_geometry(path: str | os.PathLike) -> Mesh:
    """The triangles of a mesh file (`load_mesh`'s, without materials): material 0, the file's texture
    coordinates as they are (0 where it has none)."""
    file = Path(path)
    pieces = []
    for _, geometry, pose, verts, faces, solid in _read(file)[1]:
        uv = getattr(geometry.visual, "uv", None)
        uv = None if uv is None or len(uv) != len(verts) else torch.tensor(uv, dtype=torch.float64)
        pieces.append(Mesh(verts, faces, uv, face_solid=solid).transformed(pose))
    return Mesh.concatenate(pieces)


@dataclass(frozen=True)
class MeshPiece:
    """One triangle geometry of a mesh file, as trimesh read it (`load_mesh` concatenates these in order).

    Attributes:
        node: the scene-graph node (or geometry) name.
        verts: (V, 3) float64 vertices in the node's frame, in the file's order.
        faces: (F, 3) int64 corners into `verts`.
        object_T_node: (4, 4) float64 the node's placement in the file (for glTF with `WORLD_T_GLTF`).
    """

    node: str
    verts: torch.Tensor
    faces: torch.Tensor
    object_T_node: torch.Tensor


def mesh_pieces(path: str | os.PathLike) -> list[MeshPiece]:
    """The triangle geometries of a mesh file in the order `load_mesh` and `mesh_geometry` concatenate
    them (their vertices first to last, each piece's `object_T_node` applied)."""
    return [MeshPiece(node, verts, faces, pose) for node, _, pose, verts, faces, _ in _read(Path(path))[1]]


def _image_name(material: FileMaterial) -> str:
    return str(material.image) if isinstance(material.image, Path) else "an embedded image"


def _read(file: Path):
    """(trimesh scene, [(node name, trimesh geometry, (4, 4) pose, verts, faces, face_solid)])."""
    if file.suffix.lower() not in MESH_SUFFIXES:
        raise UserError(
            f"mesh file {str(file)!r}: expected a file ending in one of {', '.join(MESH_SUFFIXES)}"
        )
    if not file.is_file():
        raise MissingFileError(f"mesh file {str(file)!r} not found")
    import trimesh  # only scenes with mesh files need it

    try:
        loaded = trimesh.load_scene(**_trimesh_source(file), process=False)
    except Exception as err:  # trimesh raises many kinds of errors on a broken file
        raise UserError(f"mesh file {str(file)!r} could not be read ({type(err).__name__}: {err})") from None
    pieces, gltf = [], file.suffix.lower() in GLTF_SUFFIXES
    for node in loaded.graph.nodes_geometry:
        world_T_node, geometry_name = loaded.graph[node]
        geometry = loaded.geometry[geometry_name]
        if not isinstance(geometry, trimesh.Trimesh) or len(geometry.faces) == 0:
            continue
        pose = torch.tensor(world_T_node, dtype=torch.float64)
        pose = WORLD_T_GLTF @ pose if gltf else pose
        verts = torch.tensor(geometry.vertices, dtype=torch.float64)
        faces = torch.tensor(geometry.faces, dtype=torch.int64)
        # A closed, outward-facing piece (its corners welded by position) is a solid; placing it by a
        # mirroring node transform opens it again (`Mesh.transformed`).
        closed = bool(trimesh.Trimesh(geometry.vertices, geometry.faces, process=True).is_volume)
        pieces.append(
            (node, geometry, pose, verts, faces, torch.full((faces.shape[0],), 0 if closed else -1))
        )
    if not pieces:
        raise UserError(f"expected a mesh file with triangles; {file} has none")
    return loaded, pieces


def _trimesh_source(file: Path) -> dict:
    """`trimesh.load_scene` arguments that read `file`.

    OBJ and OFF files are text, decoded here: as UTF-8, else as Latin-1, which takes any byte and leaves
    the ASCII numbers as they are. trimesh would decode anything but UTF-8 with charset_normalizer, a
    package torchflow does not need otherwise. Other formats (binary or JSON) trimesh reads from the path.
    """
    import trimesh

    suffix = file.suffix.lower()
    if suffix not in TEXT_MESH_SUFFIXES:
        return {"file_obj": str(file)}
    # the resolver finds the files the text names (OBJ material libraries, their textures) next to it
    resolver = trimesh.resolvers.FilePathResolver(str(file))
    return {"file_obj": io.StringIO(_text(file)), "file_type": suffix[1:], "resolver": resolver}


def _text(file: Path) -> str:
    data = file.read_bytes()
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def _describer(file: Path):
    """A function of (trimesh geometry, vertex count) -> (material key, FileMaterial, uv (V, 2) float64 or
    None, vertex colours (V, 3) float64 linear or None) for the pieces of `file`."""
    import trimesh

    suffix = file.suffix.lower()
    mtl = obj_materials(_text(file), file) if suffix == ".obj" else {}
    gltf = gltf_materials(file) if suffix in (".glb", ".gltf") else []
    linear_colours = bool(gltf) or suffix in (".glb", ".gltf")

    def describe(geometry, count: int):
        visual = geometry.visual
        colour = None
        if isinstance(visual, trimesh.visual.TextureVisuals):
            uv = visual.uv
            uv = None if uv is None or len(uv) != count else torch.tensor(uv, dtype=torch.float64)
            raw = visual.vertex_attributes.get("color") if visual.vertex_attributes else None
            colour = None if raw is None or len(raw) != count else _colours(np.asarray(raw), linear_colours)
            key, material = _material(visual.material, file, mtl, gltf)
            return key, material, uv, colour
        if visual.kind == "vertex":
            colour = _colours(np.asarray(visual.vertex_colors), linear_colours)
        return ("default",), _DEFAULT, None, colour

    return describe


def _colours(raw: np.ndarray, linear: bool) -> torch.Tensor:
    """(V, 3) float64 linear RGB of (V, 3 or 4) colours (integers scaled to [0, 1]; sRGB unless linear)."""
    values = raw[:, :3].astype(np.float64)
    if np.issubdtype(raw.dtype, np.integer):
        values = values / np.iinfo(raw.dtype).max
    values = torch.from_numpy(values)
    return values if linear else srgb_to_linear(values)


def _material(material, file: Path, mtl: dict, gltf: list) -> tuple[tuple, FileMaterial]:
    """(key, FileMaterial) of a trimesh material of `file`: from the MTL library or the glTF JSON, which
    keep what trimesh drops (exact factors, image paths, samplers, texture transforms)."""
    import trimesh

    if material is None:
        return ("default",), _DEFAULT
    name = material.name or ""
    if name in mtl:
        return ("mtl", name), mtl[name]
    if isinstance(material, trimesh.visual.material.PBRMaterial) and gltf:
        return _gltf_material(material, file, gltf)
    if isinstance(material, trimesh.visual.material.SimpleMaterial):
        colour = tuple(float(c) / 255.0 for c in np.asarray(material.diffuse)[:3])
        return ("trimesh", id(material)), FileMaterial(name, colour, material.image)
    return ("trimesh", id(material)), FileMaterial(name)


def _gltf_material(material, file: Path, gltf: list) -> tuple[tuple, FileMaterial]:
    """The glTF JSON's entry of a trimesh PBRMaterial: the one of the same name and colour factor."""
    factor = np.asarray(material.baseColorFactor if material.baseColorFactor is not None else (255,) * 4)
    matches = [
        k
        for k, entry in enumerate(gltf)
        if (entry["name"] or None) == (material.name or None)
        and np.array_equal(np.round(np.asarray(entry["factor"]) * 255).astype(np.uint8), factor[:4])
    ]
    specs = {(gltf[k]["texture"], gltf[k]["uri"], gltf[k]["wrap"], gltf[k]["uv_transform"]) for k in matches}
    if len(specs) != 1:
        raise UserError(
            f"mesh file {str(file)!r}: material {material.name!r} matches {len(matches)} glTF materials "
            "that differ in their texture; give the file's materials distinct names"
        )
    entry = gltf[matches[0]]
    image = entry["uri"] if entry["uri"] is not None else material.baseColorTexture
    if entry["texture"] and image is None:
        raise UserError(
            f"mesh file {str(file)!r}: material {material.name!r}: its embedded texture image "
            "cannot be decoded"
        )
    if not entry["texture"]:
        image = None
    colour = tuple(float(c) for c in entry["factor"][:3])
    return ("gltf", matches[0]), FileMaterial(
        entry["name"], colour, image, entry["wrap"], entry["uv_transform"]
    )
