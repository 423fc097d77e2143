"""The geometry of scene files: procedural parts (`kind = "street"`, "vehicle", "box", "grid", "prism"),
mesh files read with trimesh (`mesh = "file"`), and their placement in the object frame.

`read_part(table, folder)` reads one part from a checked TOML table (`torchflow.scene.schema.Table`);
`torchflow.scene.files.load_scene` calls it for every object and every [[objects.parts]] entry. The keys
are documented in scenes/README.md.
"""

from __future__ import annotations

import dataclasses
import io
from pathlib import Path

import torch

from torchflow.scene import primitives, transforms
from torchflow.scene.classes import CLASS_NAMES
from torchflow.scene.materials import Material
from torchflow.scene.mesh import Mesh
from torchflow.scene.schema import Table
from torchflow.scene.urban import StreetLayout, street, vehicle

__all__ = ["MATERIALS", "MESH_SUFFIXES", "PART_KINDS", "TEXT_MESH_SUFFIXES", "read_part"]

MATERIALS = {m.name.lower(): m for m in Material}
"""Material names of scene files (`Material` members in lower case) -> the material."""
MESH_SUFFIXES = (".obj", ".ply", ".glb", ".gltf", ".stl", ".off")
TEXT_MESH_SUFFIXES = (".obj", ".off")


def read_part(table: Table, folder: Path) -> Mesh:
    """One piece of geometry of a scene file (an object's table or one of its [[parts]]): a procedural
    part (`kind`) or a mesh file (`mesh`, relative to `folder`), then placed in the object frame."""
    if table.has("mesh"):
        if table.has("kind"):
            raise table.error("kind", "either kind or mesh, not both")
        mesh, kind = _mesh_file(table, folder), None
    else:
        kind = table.choice("kind", tuple(PART_KINDS))
        mesh = table.build("kind", PART_KINDS[kind], table)
    # the street and the vehicle label their own faces; other parts take their material's class
    if kind not in _LABELLED_KINDS and table.has("class"):
        mesh = mesh.labelled(CLASS_NAMES[table.choice("class", tuple(CLASS_NAMES))])
    place = _placement(table)
    return mesh if place is None else mesh.transformed(place)


def _street(table: Table) -> Mesh:
    values = {}
    for f in dataclasses.fields(StreetLayout):
        if isinstance(f.default, tuple):
            low_high = table.vector(f.name, 2, f.default, low=0.0)
            if low_high[0] > low_high[1] or (f.name != "building_gap" and low_high[0] <= 0):
                raise table.error(
                    f.name, "[min, max] with 0 < min <= max (building_gap: 0 <= min)", list(low_high)
                )
            values[f.name] = low_high
        elif f.name == "cross_x":
            values[f.name] = table.number(f.name, f.default)
        else:
            values[f.name] = table.number(f.name, f.default, positive=f.name != "setback", minimum=0.0)
    return street(StreetLayout(**values), seed=table.integer("seed", 0, minimum=0))


def _vehicle(table: Table) -> Mesh:
    size = (table.number(k, d, positive=True) for k, d in (("length", 4.2), ("width", 1.8), ("height", 1.5)))
    paint = int(MATERIALS[table.choice("paint", tuple(MATERIALS), "paint")])
    return vehicle(*size, paint=paint)


def _box(table: Table) -> Mesh:
    center, size = table.vector("center", 3), table.vector("size", 3, low=0.0, positive=True)
    return primitives.box(center, size, _material(table), bottom=table.boolean("bottom", True))


def _grid(table: Table) -> Mesh:
    corner, edge_u, edge_v = (table.vector(k, 3) for k in ("corner", "edge_u", "edge_v"))
    nu, nv = table.integer("nu", 1, minimum=1), table.integer("nv", 1, minimum=1)
    return primitives.grid(corner, edge_u, edge_v, nu, nv, _material(table))


def _prism(table: Table) -> Mesh:
    center = table.vector("center", 3)
    radius, width = table.number("radius", positive=True), table.number("width", positive=True)
    return primitives.prism(center, radius, width, table.integer("sides", 8, minimum=3), _material(table))


PART_KINDS = {"street": _street, "vehicle": _vehicle, "box": _box, "grid": _grid, "prism": _prism}
"""The procedural parts: `kind` -> the reader of its keys."""
_LABELLED_KINDS = ("street", "vehicle")


def _material(table: Table) -> int:
    return int(MATERIALS[table.choice("material", tuple(MATERIALS), "road")])


def _mesh_file(table: Table, folder: Path) -> Mesh:
    """A triangle mesh read with trimesh; all geometries of a multi-mesh file (GLB) are concatenated."""
    relative = table.string("mesh")
    file = folder / relative
    if file.suffix.lower() not in MESH_SUFFIXES:
        raise table.error("mesh", f"a mesh file ending in one of {', '.join(MESH_SUFFIXES)}", relative)
    if not file.is_file():
        raise table.error("mesh", f"an existing mesh file (looked for {file})", relative)
    import trimesh  # only scenes with mesh files need it

    try:
        loaded = trimesh.load_scene(**_trimesh_source(file), process=False)
    except Exception as err:  # trimesh raises many kinds of errors on a broken file
        raise table.error(
            "mesh", f"a readable mesh file; {file} could not be read ({type(err).__name__}: {err})"
        ) from None
    pieces = []
    for node in loaded.graph.nodes_geometry:
        world_T_node, geometry_name = loaded.graph[node]
        geometry = loaded.geometry[geometry_name]
        if not isinstance(geometry, trimesh.Trimesh) or len(geometry.faces) == 0:
            continue
        pose = torch.tensor(world_T_node, dtype=torch.float64)
        verts = torch.tensor(geometry.vertices, dtype=torch.float64)
        uv = getattr(geometry.visual, "uv", None)
        uv = None if uv is None or len(uv) != len(verts) else torch.tensor(uv, dtype=torch.float64)
        faces = torch.tensor(geometry.faces, dtype=torch.int64)
        # A closed, outward-facing piece (its corners welded by position) is a solid; placing it by a
        # mirroring node transform opens it again (`Mesh.transformed`).
        closed = bool(trimesh.Trimesh(geometry.vertices, geometry.faces, process=True).is_volume)
        solid = torch.full((faces.shape[0],), 0 if closed else -1)
        pieces.append(table.build("mesh", Mesh, verts, faces, uv, face_solid=solid).transformed(pose))
    if not pieces:
        raise table.error("mesh", f"a mesh file with triangles; {file} has none")
    mesh = Mesh.concatenate(pieces)
    return Mesh(mesh.verts, mesh.faces, mesh.uv, _material(table), mesh.face_solid)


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
    data = file.read_bytes()
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    # the resolver finds the files the text names (OBJ material libraries, their textures) next to it
    resolver = trimesh.resolvers.FilePathResolver(str(file))
    return {"file_obj": io.StringIO(text), "file_type": suffix[1:], "resolver": resolver}


def _placement(table: Table) -> torch.Tensor | None:
    """object_T_part from `transform` (4×4) or `scale`, `rotation_deg` [yaw, pitch, roll], `translation`."""
    similarity = ("scale", "rotation_deg", "translation")
    if table.has("transform"):
        if any(table.has(k) for k in similarity):
            raise table.error("transform", "either transform or scale/rotation_deg/translation, not both")
        matrix = torch.tensor(table.matrix("transform", 4, 4), dtype=torch.float64)
        if not torch.equal(matrix[3], torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64)):
            raise table.error(
                "transform", "an affine 4×4 matrix whose last row is [0, 0, 0, 1]", matrix.tolist()
            )
        if float(torch.linalg.det(matrix[:3, :3])) <= 0:
            raise table.error(
                "transform", "a matrix with a positive determinant (a mirror would flip front faces)"
            )
        return matrix
    if not any(table.has(k) for k in similarity):
        return None
    scale = table.number_or_vector("scale", 3, 1.0, positive=True)
    yaw, pitch, roll = table.vector("rotation_deg", 3, (0.0, 0.0, 0.0))
    rotation = transforms.rotation_zyx(yaw, pitch, roll) @ torch.diag(
        torch.tensor(scale, dtype=torch.float64)
    )
    return transforms.rigid(rotation, table.vector("translation", 3, (0.0, 0.0, 0.0)))
