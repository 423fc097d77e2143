"""Scene files: a declarative TOML description of a `Scene`, read by `load_scene`.

The format is documented key by key in scenes/README.md; scenes/urban.toml is the paper's complex
urban sequence and scenes/crate.toml an example with a mesh file. Every key is checked: a typo, a
missing key or a bad value raises a ValueError naming the file, the key path (``objects[2].trajectory
.speed``, arrays counted from 0) and what was expected.
"""

from __future__ import annotations

import dataclasses
import errno
import io
import os
from pathlib import Path

import torch

from torchflow.camera import Intrinsics
from torchflow.errors import MissingFileError
from torchflow.scene import primitives, transforms
from torchflow.scene.classes import CLASS_NAMES
from torchflow.scene.lighting import Lighting
from torchflow.scene.materials import Material
from torchflow.scene.mesh import Mesh
from torchflow.scene.scene import CameraRig, Scene, SceneObject
from torchflow.scene.schema import SceneFileError, Table
from torchflow.scene.textures import default_textures
from torchflow.scene.trajectory import (
    CameraAxes,
    ConstantVelocity,
    Keyframes,
    OnboardCamera,
    Static,
    Trajectory,
)
from torchflow.scene.urban import StreetLayout, street, vehicle

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser, packaged as tomli
    try:
        import tomli as tomllib
    except ModuleNotFoundError:
        tomllib = None

MATERIALS = {m.name.lower(): m for m in Material}
TRAJECTORY_TYPES = ("static", "constant_velocity", "onboard", "keyframes")
MESH_SUFFIXES = (".obj", ".ply", ".glb", ".gltf", ".stl", ".off")
TEXT_MESH_SUFFIXES = (".obj", ".off")


def load_scene(path: str | os.PathLike) -> Scene:
    """Read a scene file.

    Args:
        path: a TOML scene file; mesh files named in it are found relative to its folder.

    Returns:
        The Scene it describes.

    Raises:
        FileNotFoundError: the scene file does not exist.
        ValueError: the file is not valid TOML, or a key is unknown, missing or has a bad value, or a
            mesh file is missing or broken; the message names the file and the key path.
        ImportError: on Python 3.10 without the `tomli` package.

    Example:
        >>> scene = load_scene("scenes/urban.toml")
        >>> scene.num_frames, scene.fps
        (10, 24.0)
    """
    if tomllib is None:
        raise ImportError("reading scene files on Python 3.10 needs the 'tomli' package: pip install tomli")
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(errno.ENOENT, "scene file not found", str(path))
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise SceneFileError(f"{path}: not a valid TOML file: {err}") from None
    root = Table(data, "", str(path))
    scene_table = root.table("scene")
    fps = scene_table.number("fps", 24.0, positive=True)
    num_frames = scene_table.integer("num_frames", minimum=1)
    name = scene_table.string("name", path.stem)
    road_texture = scene_table.integer("road_texture", 1, minimum=1)
    if road_texture > 4:
        raise scene_table.error("road_texture", "an integer in 1..4 (the paper's T1-T4)", road_texture)
    meta = scene_table.free_table("meta")
    scene_table.finish()
    camera = _camera(root.table("camera"), fps)
    objects, ids = [], {}
    for index, table in enumerate(root.tables("objects")):
        obj = _object(table, fps, path.parent)
        if obj.object_id in ids:
            raise table.error(
                "id", f"an id not used by another object (objects[{ids[obj.object_id]}])", obj.object_id
            )
        ids[obj.object_id] = index
        objects.append(obj)
    own = _textures(root, path.parent) if root.has("textures") else {}
    lighting = _lighting(root.table("lighting")) if root.has("lighting") else Lighting()
    root.finish()
    textures = {**default_textures(road_texture), **own}
    return Scene(
        tuple(objects), camera, num_frames, fps, name=name, meta=meta, textures=textures, lighting=lighting
    )


def _lighting(table: Table) -> Lighting:
    """[lighting]: the sun, ambient light and sky gradient (`torchflow.scene.lighting.Lighting`)."""
    default = Lighting()
    direction = table.vector("sun_direction", 3, default.sun_direction)
    if not any(direction):
        raise table.error("sun_direction", "a non-zero direction", list(direction))
    lighting = Lighting(
        sun_direction=direction,
        sun=table.number("sun", default.sun, minimum=0.0),
        ambient=table.number("ambient", default.ambient, minimum=0.0),
        sky_horizon=table.vector("sky_horizon", 3, default.sky_horizon, low=0.0, high=1.0),
        sky_zenith=table.vector("sky_zenith", 3, default.sky_zenith, low=0.0, high=1.0),
    )
    table.finish()
    return lighting


def _textures(root: Table, folder: Path) -> dict:
    """[textures.<material>] tables: image = "file.png" (relative to the scene file), metres = [w, h]."""
    from torchflow.io import read_png
    from torchflow.scene.textures import Texture

    textures = {}
    table = root.table("textures")
    for material in list(table.data):
        if material not in MATERIALS:
            raise SceneFileError(
                f"{table.source}: {table.key_path(material)}: unknown material; expected one of "
                + ", ".join(f'"{m}"' for m in MATERIALS)
            )
        entry = table.table(material)
        relative = entry.string("image")
        file = folder / relative
        if not file.is_file():
            raise entry.error("image", f"an existing PNG file (looked for {file})", relative)
        try:
            pixels = read_png(file)
        except ValueError as err:
            raise entry.error("image", f"a readable 8- or 16-bit PNG ({err})", relative) from None
        metres = entry.vector("metres", 2, low=0.0, positive=True)
        entry.finish()
        image = torch.as_tensor(pixels.astype("float32") / (65535.0 if pixels.dtype.itemsize == 2 else 255.0))
        image = image[..., None].expand(*image.shape, 3) if image.dim() == 2 else image[..., :3]
        textures[int(MATERIALS[material])] = entry.build(
            "image", Texture, image.permute(2, 0, 1).contiguous(), metres
        )
    table.finish()
    return textures


# --- camera and objects -----------------------------------------------------------------------------


def _camera(table: Table, fps: float) -> CameraRig:
    width, height = table.integer("width", minimum=1), table.integer("height", minimum=1)
    lens, pixels = ("focal_mm", "sensor_width_mm"), ("fx", "fy", "cx", "cy")
    given_lens = [k for k in lens if table.has(k)]
    if given_lens and any(table.has(k) for k in pixels):
        raise table.error(given_lens[0], "either focal_mm + sensor_width_mm or fx, fy (cx, cy), not both")
    if any(table.has(k) for k in pixels):
        fx, fy = table.number("fx", positive=True), table.number("fy", positive=True)
        cx, cy = table.number("cx", width / 2.0), table.number("cy", height / 2.0)
        intrinsics = Intrinsics(fx, fy, cx, cy, width, height)
    else:
        focal_mm = table.number(
            "focal_mm", positive=True, expected="a focal length in mm > 0 (or give fx, fy)"
        )
        sensor_mm = table.number("sensor_width_mm", positive=True)
        intrinsics = Intrinsics.from_focal_length(focal_mm, sensor_mm, width=width, height=height)
    baseline = table.number("baseline", positive=True) if table.has("baseline") else None
    trajectory = _trajectory(table.table("trajectory"), fps, camera=True)
    table.finish()
    return CameraRig(intrinsics, trajectory, baseline)


def _object(table: Table, fps: float, folder: Path) -> SceneObject:
    name = table.string("name")
    object_id = table.integer("id", minimum=0)
    if table.has("parts"):
        if table.has("kind") or table.has("mesh"):
            raise table.error("parts", "either kind/mesh or [[parts]] on an object, not both")
        parts = table.tables("parts", minimum=1)
        mesh = Mesh.concatenate([_part(part, folder) for part in parts])
    elif table.has("kind") or table.has("mesh"):
        mesh = _part(table, folder)
    else:
        raise table.error(
            "kind",
            'a geometry: kind = "street" | "vehicle" | "box" | "grid" | "prism", mesh = "file", or [[parts]]',
        )
    trajectory = (
        _trajectory(table.table("trajectory"), fps, camera=False) if table.has("trajectory") else Static()
    )
    table.finish()
    return SceneObject(name, mesh, object_id, trajectory)


# --- geometry ---------------------------------------------------------------------------------------


def _part(table: Table, folder: Path) -> Mesh:
    """One piece of geometry: a procedural part or a mesh file, then placed in the object frame."""
    if table.has("mesh"):
        if table.has("kind"):
            raise table.error("kind", "either kind or mesh, not both")
        mesh, kind = _mesh_file(table, folder), None
    else:
        kind = table.choice("kind", tuple(_KINDS))
        mesh = table.build("kind", _KINDS[kind], table)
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


_KINDS = {"street": _street, "vehicle": _vehicle, "box": _box, "grid": _grid, "prism": _prism}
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


# --- trajectories -----------------------------------------------------------------------------------


def _trajectory(table: Table, fps: float, *, camera: bool) -> Trajectory:
    kind = table.choice("type", TRAJECTORY_TYPES)
    if kind == "onboard":
        if not camera:
            expected = '"static", "constant_velocity" or "keyframes" ("onboard" is for the camera only)'
            raise table.error("type", expected, kind)
        period_s = table.number("period_frames", fps, positive=True) / fps
        trajectory = table.build(
            "type",
            OnboardCamera,
            start=table.vector("start", 3, (0.0, 0.0, 1.5)),
            speed=table.number("speed", 0.0, minimum=0.0, expected="a speed in m/s >= 0"),
            heading_deg=table.number("heading_deg", 0.0),
            yaw_amplitude_deg=table.number("yaw_amplitude_deg", 0.0),
            pitch_amplitude_deg=table.number("pitch_amplitude_deg", 0.0),
            period_s=period_s,
        )
        table.finish()
        return trajectory
    if kind == "static":
        angles = (table.number(k, 0.0) for k in ("yaw_deg", "pitch_deg", "roll_deg"))
        trajectory = Static(table.vector("position", 3, (0.0, 0.0, 0.0)), *angles)
    elif kind == "constant_velocity":
        start, velocity = table.vector("start", 3), table.vector("velocity", 3)
        trajectory = ConstantVelocity(start, velocity, table.number("yaw_deg", 0.0))
    else:
        trajectory = _keyframes(table, fps)
    table.finish()
    return CameraAxes(trajectory) if camera else trajectory


def _keyframes(table: Table, fps: float) -> Keyframes:
    if table.has("frames") == table.has("times"):
        raise table.error("frames", "exactly one of frames (frame numbers) or times (seconds)")
    if table.has("frames"):
        times = [frame / fps for frame in table.numbers("frames")]
        key = "frames"
    else:
        times, key = table.numbers("times"), "times"
    if not times or any(b <= a for a, b in zip(times, times[1:], strict=False)):
        raise table.error(key, "a non-empty, strictly increasing list", table.raw(key))
    n = len(times)
    positions = table.vectors("positions", 3, n)
    angles = [table.number_or_list(k, n, 0.0) for k in ("yaw_deg", "pitch_deg", "roll_deg")]
    poses = [
        transforms.rigid(transforms.rotation_zyx(yaw, pitch, roll), position)
        for position, yaw, pitch, roll in zip(positions, *angles, strict=True)
    ]
    return Keyframes(times, poses)
