"""The geometry of scene files: procedural parts (`kind = "street"`, "vehicle", "box", "grid", "prism",
and the street furniture of `torchflow.scene.builders`: "tree", "pole", "street_light", ...), mesh
files read with trimesh (`mesh = "file"`), and their placement in the object frame.

`read_part(table, folder)` reads one part from a checked TOML table
(`torchflow.scene.loading.schema.Table`); `torchflow.scene.loading.scene_files.load_scene` calls it for
every object and every [[objects.parts]] entry, and `read_deformation` for every object (a vertex
animation file, or the skin and animation of its glTF / GLB mesh). The keys are documented in
scenes/README.md.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from torchflow.scene import builders, primitives, transforms
from torchflow.scene.classes import CLASS_NAMES
from torchflow.scene.deformation import Deformation
from torchflow.scene.loading.deformation_files import load_vertex_animation
from torchflow.scene.loading.gltf_skins import GltfRig, load_rig
from torchflow.scene.loading.mesh_files import (
    FIRST_FILE_MATERIAL,
    GLTF_SUFFIXES,
    MESH_SUFFIXES,
    MeshFile,
    load_mesh,
    mesh_geometry,
)
from torchflow.scene.loading.schema import Table
from torchflow.scene.materials import Material
from torchflow.scene.mesh import Mesh
from torchflow.scene.urban import StreetLayout, street, vehicle

__all__ = ["ANIMATION_KEYS", "MATERIALS", "PART_KINDS", "MeshFiles", "read_deformation", "read_part"]

MATERIALS = {m.name.lower(): m for m in Material}
"""Material names of scene files (`Material` members in lower case) -> the material."""
ANIMATION_KEYS = ("animation", "animation_speed", "animation_offset_s", "animation_loop")
"""The keys of an object whose glTF / GLB mesh plays one of its animations."""


def read_part(table: Table, folder: Path, files: MeshFiles) -> Mesh:
    """One piece of geometry of a scene file (an object's table or one of its [[parts]]): a procedural
    part (`kind`) or a mesh file (`mesh`, relative to `folder`, read through `files`), then placed in the
    object frame."""
    if table.has("mesh"):
        if table.has("kind"):
            raise table.error("kind", "either kind or mesh, not both")
        mesh, kind = _mesh_file(table, folder, files), "mesh"
    else:
        kind = table.choice("kind", tuple(PART_KINDS))
        mesh = table.build("kind", PART_KINDS[kind], table)
    # the street and the vehicle label their own faces; other parts take their material's class
    if kind not in _LABELLED_KINDS and table.has("class"):
        mesh = mesh.labelled(_class(table, "class"))
    place = _placement(table)
    return mesh if place is None else mesh.transformed(place)


def read_deformation(table: Table, folder: Path, files: MeshFiles, num_verts: int) -> Deformation | None:
    """The deformation of a scene file's object of `num_verts` vertices: `vertex_animation` (an .npz file
    relative to `folder`, object-frame vertices), else the skin and animations of its own glTF / GLB
    `mesh` (read once through `files`; `ANIMATION_KEYS`: glTF time = scene time * animation_speed +
    animation_offset_s, looping unless animation_loop is false), placed as the mesh is; None for a
    rigid object."""
    given = [key for key in ANIMATION_KEYS if table.has(key)]
    rig = None
    if table.has("mesh") and Path(table.string("mesh")).suffix.lower() in GLTF_SUFFIXES:
        rig = table.build("mesh", files.rig, folder / table.string("mesh"))
    if table.has("vertex_animation"):
        if given or rig is not None:
            expected = "either vertex_animation or the glTF / GLB mesh's own skin and animations, not both"
            raise table.error("vertex_animation", expected)
        relative = table.string("vertex_animation")
        deformation = table.build("vertex_animation", load_vertex_animation, folder / relative)
        table.build("vertex_animation", deformation.check, num_verts, f"{relative!r}")
        return deformation
    if rig is None:
        if given:
            raise table.error(given[0], 'a glTF / GLB mesh with a skin or animations (mesh = "file.glb")')
        return None
    place = _placement(table)
    return table.build(
        "animation",
        rig.skin,
        table.string("animation") if table.has("animation") else None,
        speed=table.number("animation_speed", 1.0),
        offset_s=table.number("animation_offset_s", 0.0),
        loop=table.boolean("animation_loop", True),
        object_T_mesh=place,
    )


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


# The street furniture of `torchflow.scene.builders`: kind -> (builder, its keys in order with defaults,
# whether it takes a seed). Every size is a positive number of metres.
_FURNITURE = {
    "tree": (builders.tree, (("height", 6.0), ("canopy_radius", 2.0)), True),
    "pole": (builders.pole, (("height", 4.0), ("radius", 0.06)), False),
    "street_light": (builders.street_light, (("height", 6.0), ("arm_length", 1.5)), False),
    "traffic_sign": (builders.traffic_sign, (("height", 2.5), ("size", 0.6)), True),
    "traffic_light": (builders.traffic_light, (("height", 3.2),), False),
    "bench": (builders.bench, (("length", 1.8),), False),
    "bin": (builders.bin, (("height", 0.9), ("radius", 0.25)), False),
    "fence": (builders.fence, (("length", 10.0), ("height", 1.1), ("post_spacing", 2.5)), False),
}


def _furniture_reader(kind: str):
    builder, keys, seeded = _FURNITURE[kind]

    def read(table: Table) -> Mesh:
        sizes = [table.number(key, default, positive=True) for key, default in keys]
        seed = [table.integer("seed", 0, minimum=0)] if seeded else []
        return table.build("kind", builder, *sizes, *seed)

    return read


PART_KINDS = {
    "street": _street,
    "vehicle": _vehicle,
    "box": _box,
    "grid": _grid,
    "prism": _prism,
    **{kind: _furniture_reader(kind) for kind in _FURNITURE},
}
"""The procedural parts: `kind` -> the reader of its keys."""
_LABELLED_KINDS = ("street", "vehicle", "mesh", *_FURNITURE)  # a mesh file reads its own class keys


def _class(table: Table, key: str) -> int:
    return int(CLASS_NAMES[table.choice(key, tuple(CLASS_NAMES))])


def _material(table: Table) -> int:
    return int(MATERIALS[table.choice("material", tuple(MATERIALS), "road")])


class MeshFiles:
    """The mesh files one scene file has read (each read once) and the textures of their materials,
    whose ids follow each other from `FIRST_FILE_MATERIAL`; and the skins of its glTF files."""

    def __init__(self):
        self.files: dict[Path, MeshFile] = {}
        self.textures: dict = {}
        self.rigs: dict[Path, GltfRig | None] = {}

    def rig(self, file: Path) -> GltfRig | None:
        """`load_rig(file)`, read once per file."""
        key = file.resolve()
        if key not in self.rigs:
            self.rigs[key] = load_rig(file)
        return self.rigs[key]

    def load(self, file: Path) -> MeshFile:
        key = file.resolve()
        if key not in self.files:
            first = max(self.textures, default=FIRST_FILE_MATERIAL - 1) + 1
            self.files[key] = load_mesh(file, first_material=first)
            self.textures.update(self.files[key].textures)
        return self.files[key]


def _mesh_file(table: Table, folder: Path, files: MeshFiles) -> Mesh:
    """A mesh file read with trimesh (`torchflow.scene.loading`): with the `material` given, every face
    that material and the file's uv as they are; without, the file's own materials and its `classes`."""
    relative = table.string("mesh")
    file = folder / relative
    if file.suffix.lower() not in MESH_SUFFIXES:
        raise table.error("mesh", f"a mesh file ending in one of {', '.join(MESH_SUFFIXES)}", relative)
    if not file.is_file():
        raise table.error("mesh", f"an existing mesh file (looked for {file})", relative)
    if table.has("material"):
        if table.has("classes"):
            raise table.error("classes", "classes by the file's names only where it keeps its own materials "
                              "(no material key)")  # fmt: skip
        mesh = table.build("mesh", mesh_geometry, file)
        mesh = Mesh(mesh.verts, mesh.faces, mesh.uv, _material(table), mesh.face_solid)
        return mesh.labelled(_class(table, "class")) if table.has("class") else mesh
    asset = table.build("mesh", files.load, file)
    mesh = asset.mesh
    if table.has("class"):
        mesh = mesh.labelled(_class(table, "class"))
    if not table.has("classes"):
        return mesh
    classes = table.table("classes")
    face_class = mesh.face_class
    for name in list(classes.data):
        faces = asset.faces_named(name)
        if not bool(faces.any()):
            known = sorted({*asset.material_names, *asset.node_names} - {""})
            raise classes.error(name, "a material or node name of the file: " + ", ".join(map(repr, known)))
        face_class = torch.where(faces, int(_class(classes, name)), face_class)
    classes.finish()
    return Mesh(mesh.verts, mesh.faces, mesh.uv, mesh.face_material, mesh.face_solid, face_class,
                mesh.vertex_colour)  # fmt: skip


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
