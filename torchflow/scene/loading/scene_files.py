"""Scene files: a declarative TOML description of a `Scene`, read by `load_scene`.

The format is documented key by key in scenes/README.md; scenes/urban.toml is the paper's complex
urban sequence and scenes/crate.toml an example with a mesh file. Every key is checked: a typo, a
missing key or a bad value raises a ValueError naming the file, the key path (``objects[2].trajectory
.speed``, arrays counted from 0) and what was expected.
"""

from __future__ import annotations

import dataclasses
import errno
import os
from pathlib import Path

import torch

from torchflow.arguments import check_size
from torchflow.camera import Intrinsics
from torchflow.errors import MissingFileError
from torchflow.scene import transforms
from torchflow.scene.factors import Factors
from torchflow.scene.lighting import Lighting
from torchflow.scene.loading.part_motions import part_motion, read_part_motion
from torchflow.scene.loading.people_files import PEOPLE_KINDS, read_person
from torchflow.scene.loading.scene_parts import MATERIALS, PART_KINDS, MeshFiles, read_deformation, read_part
from torchflow.scene.loading.scene_roads import lane_trajectory, read_road
from torchflow.scene.loading.schema import SceneFileError, Table
from torchflow.scene.mesh import Mesh
from torchflow.scene.presets import FACTOR_STRENGTHS, apply_strengths
from torchflow.scene.scene import CameraRig, Scene, SceneObject
from torchflow.scene.textures import default_textures
from torchflow.scene.trajectory import (
    CameraAxes,
    ConstantVelocity,
    Keyframes,
    OnboardCamera,
    Static,
    Trajectory,
)

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser, packaged as tomli
    try:
        import tomli as tomllib
    except ModuleNotFoundError:
        tomllib = None

__all__ = ["BYTES_PER_PIXEL", "TRAJECTORY_TYPES", "load_scene"]

TRAJECTORY_TYPES = ("static", "constant_velocity", "onboard", "keyframes", "lane")
BYTES_PER_PIXEL = 1024
"""A rough estimate of the working memory a pixel of a scene file's camera takes when its pairs are
rendered (rasters of both frames at the default supersampling, the ground truth and the images): 1 KiB.
A camera whose width × height × BYTES_PER_PIXEL exceeds the memory available is refused on load."""


def load_scene(path: str | os.PathLike) -> Scene:
    """Read a scene file.

    Args:
        path: a TOML scene file; mesh and image files named in it are found relative to its folder.

    Returns:
        The Scene it describes.

    Raises:
        FileNotFoundError: the scene file does not exist.
        ValueError: `path` is a folder, the file is not valid TOML, or a key is unknown, missing or has a
            bad value, or a mesh or image file is missing or broken, or the camera's image is too large
            for the memory available; the message names the file and the key path.
        ImportError: on Python 3.10 without the `tomli` package.

    Example:
        >>> scene = load_scene("scenes/urban.toml")
        >>> scene.num_frames, scene.fps
        (10, 24.0)
    """
    if tomllib is None:
        raise ImportError("reading scene files on Python 3.10 needs the 'tomli' package: pip install tomli")
    path = Path(path)
    if path.is_dir():
        inside = sorted(p.name for p in path.glob("*.toml"))
        hint = f"; scene files in it: {', '.join(inside)}" if inside else "; it holds no .toml file"
        raise SceneFileError(f"path {str(path)!r} is a folder, not a scene file (a .toml file){hint}")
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
    road = read_road(root.table("road")) if root.has("road") else None
    camera = _camera(root.table("camera"), fps, road)
    objects, ids, mesh_files = [], {}, MeshFiles()
    if road is not None:
        objects, ids = [road.object], {road.object.object_id: "road"}
    for index, table in enumerate(root.tables("objects")):
        obj = _object(table, fps, path.parent, mesh_files, road)
        if obj.object_id in ids:
            other = "[road]" if ids[obj.object_id] == "road" else f"objects[{ids[obj.object_id]}]"
            raise table.error("id", f"an id not used by another object ({other})", obj.object_id)
        ids[obj.object_id] = index
        objects.append(obj)
    own = _textures(root, path.parent) if root.has("textures") else {}
    lighting = _lighting(root.table("lighting"), path.parent) if root.has("lighting") else Lighting()
    factors = root.table("factors") if root.has("factors") else None
    root.finish()
    textures = {**default_textures(road_texture, objects=objects), **own, **mesh_files.textures}
    scene = Scene(
        tuple(objects), camera, num_frames, fps, name=name, meta=meta, textures=textures, lighting=lighting
    )
    return scene if factors is None else _factors(factors, scene)


def _lighting(table: Table, folder: Path) -> Lighting:
    """[lighting]: the sun, ambient light, sky gradient, light colour and environment map (`Lighting`);
    `environment` is an EXR or PNG path relative to the scene file's folder."""
    default = Lighting()
    environment = None
    if table.has("environment"):
        relative = table.string("environment")
        environment = folder / relative
        if not environment.is_file():
            expected = f"an existing EXR or PNG file (looked for {environment})"
            raise table.error("environment", expected, relative)
    direction = table.vector("sun_direction", 3, default.sun_direction)
    if not any(direction):
        raise table.error("sun_direction", "a non-zero direction", list(direction))
    lighting = Lighting(
        sun_direction=direction,
        sun=table.number("sun", default.sun, minimum=0.0),
        ambient=table.number("ambient", default.ambient, minimum=0.0),
        sky_horizon=table.vector("sky_horizon", 3, default.sky_horizon, low=0.0, high=1.0),
        sky_zenith=table.vector("sky_zenith", 3, default.sky_zenith, low=0.0, high=1.0),
        colour=table.vector("colour", 3, default.colour, low=0.0),
        environment=environment,
        environment_rotation_deg=table.number("environment_rotation_deg", 0.0),
        environment_ambient=table.boolean("environment_ambient", False),
    )
    table.finish()
    return lighting


def _factors(table: Table, scene: Scene) -> Scene:
    """[factors]: the scene with its image-formation factors set.

    A key is either a factor record's name with a table of its fields (`[factors.fog] density = 0.02`,
    the records of `Factors`) or a strength's name with a number (`fog = 0.02`, the names and ranges of
    `presets.FACTOR_STRENGTHS`, applied as `presets.apply_strengths` applies them, after the records).
    """
    kinds = {f.name: type(getattr(scene.factors, f.name)) for f in dataclasses.fields(Factors)}
    records, strengths = {}, {}
    for name in dict.fromkeys([*kinds, *FACTOR_STRENGTHS]):
        if not table.has(name):
            continue
        value = table.data[name]
        if isinstance(value, dict) and name in kinds:
            records[name] = _record(table, name, kinds[name])
        elif name in FACTOR_STRENGTHS:
            expected = f"a number, the strength ({FACTOR_STRENGTHS[name].sets})"
            strengths[name] = table.number(name, expected=expected)
        else:
            raise table.error(name, f"a table [factors.{name}] of {kinds[name].__name__}'s fields", value)
    table.finish()
    if "dusk" in strengths and "hour" in strengths:
        raise table.error("hour", "either dusk (a blend towards dusk) or hour (the time of day), not both")
    scene = scene.with_factors(**records) if records else scene
    for name in FACTOR_STRENGTHS:  # apply_strengths' order
        if name in strengths:
            scene = table.build(name, apply_strengths, scene, {name: strengths[name]})
    return scene


def _record(parent: Table, key: str, kind) -> object:
    """[factors.<key>]: a factor record (`Fog`, `MotionBlur`, ...) from its fields, each optional."""
    table, values = parent.table(key), {}
    for field in dataclasses.fields(kind):
        if not table.has(field.name):
            continue
        default = field.default
        if isinstance(default, bool):
            values[field.name] = table.boolean(field.name)
        elif isinstance(default, int):
            values[field.name] = table.integer(field.name)
        elif isinstance(default, tuple):
            values[field.name] = table.vector(field.name, len(default))
        else:
            values[field.name] = table.number(field.name)
    table.finish()
    return parent.build(key, kind, **values)


def _textures(root: Table, folder: Path) -> dict:
    """[textures.<material>] tables: image = "file.png" (relative to the scene file), metres = [w, h]."""
    from torchflow.io import read_png  # only scenes with their own textures need it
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


def _camera(table: Table, fps: float, road=None) -> CameraRig:
    width, height = table.integer("width", minimum=1), table.integer("height", minimum=1)
    table.build("width", check_size, (height, width), "the image", bytes_per_pixel=BYTES_PER_PIXEL)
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
        intrinsics = Intrinsics.from_focal_length(focal_mm, sensor_mm, size=(height, width))
    baseline = table.number("baseline", positive=True) if table.has("baseline") else None
    trajectory = _trajectory(table.table("trajectory"), fps, camera=True, road=road)
    table.finish()
    return CameraRig(intrinsics, trajectory, baseline)


_KINDS = " | ".join(f'"{kind}"' for kind in PART_KINDS)


def _finished(mesh: Mesh, part: Table) -> Mesh:
    """`mesh`, read from `part`, once `part` is checked for keys that nothing read (a typo)."""
    part.finish()
    return mesh


def _object(table: Table, fps: float, folder: Path, mesh_files: MeshFiles, road=None) -> SceneObject:
    name = table.string("name")
    object_id = table.integer("id", minimum=0)
    if isinstance(table.data.get("kind"), str) and table.data["kind"] in PEOPLE_KINDS:
        return read_person(table, name, object_id)
    if table.has("parts"):
        if table.has("kind") or table.has("mesh"):
            raise table.error("parts", "either kind/mesh or [[parts]] on an object, not both")
        parts = table.tables("parts", minimum=1)
        meshes = [read_part(part, folder, mesh_files) for part in parts]
        motions = [
            read_part_motion(part, m, k, lambda keys: _keyframes(keys, fps))
            for k, (part, m) in enumerate(zip(parts, meshes, strict=True))
        ]
        mesh = Mesh.concatenate([_finished(m, part) for m, part in zip(meshes, parts, strict=True)])
    elif table.has("kind") or table.has("mesh"):
        mesh = read_part(table, folder, mesh_files)
        meshes, motions = [mesh], [read_part_motion(table, mesh, 0, lambda keys: _keyframes(keys, fps))]
    else:
        raise table.error(
            "kind",
            f'a geometry: kind = {_KINDS}, mesh = "file", or [[parts]]; or kind = "pedestrian" | "cyclist"',
        )
    trajectory = (
        _trajectory(table.table("trajectory"), fps, camera=False, road=road)
        if table.has("trajectory")
        else Static()
    )
    deformation = read_deformation(table, folder, mesh_files, mesh.verts.shape[0])
    table.finish()
    moving_parts = part_motion(motions, meshes, trajectory)
    if deformation is not None and moving_parts is not None:
        raise table.error(
            "parts",
            "either moving parts or a vertex animation / skin on one object, not both (the "
            "deformation of an object is one of them)",
        )
    return SceneObject(name, mesh, object_id, trajectory, deformation=deformation or moving_parts)


# --- trajectories -----------------------------------------------------------------------------------


def _trajectory(table: Table, fps: float, *, camera: bool, road=None) -> Trajectory:
    kind = table.choice("type", TRAJECTORY_TYPES)
    if kind == "lane":  # along a route of [road] (scene_roads)
        path = lane_trajectory(table, road, camera=camera)
        return CameraAxes(path) if camera else path
    if kind == "onboard":
        if not camera:
            expected = '"static", "constant_velocity", "keyframes" or "lane" ("onboard": the camera only)'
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
