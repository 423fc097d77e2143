"""The scene model: rigid objects on trajectories, a camera rig, frame rate, textures and light.

A scene describes what exists and how it moves; it holds no rasterisation code. The renderer reads it
at a frame through `torchflow.view.FrameView.of`, which composes every transform in float64 relative to
the camera before anything is cast to the render dtype, so a scene 100 km from the origin renders as
well as one at the origin.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field, replace
from functools import cached_property

import torch

from torchflow.camera import Intrinsics
from torchflow.errors import UserError
from torchflow.scene import transforms
from torchflow.scene.deformation import Deformation, check_deformation, face_parts
from torchflow.scene.factors import Factors
from torchflow.scene.lighting import Lighting
from torchflow.scene.mesh import Mesh
from torchflow.scene.trajectory import Static, Trajectory, rigid_pose

__all__ = ["CAMERAS", "CameraRig", "Scene", "SceneGeometry", "SceneObject", "check_trajectory"]


def check_trajectory(trajectory, name: str) -> Trajectory:
    """`trajectory` after checking, once where it enters a scene, that it gives a rigid pose.

    A pose with a scaled, sheared, mirrored or zero rotation would render a wrong image and wrong flow
    without a word; `rigid_pose` (orthonormal with det +1 within `RIGID_TOLERANCE`) checks the pose at
    t = 0. (`Keyframes` checks each of its poses when it is made; the library's other trajectories are
    rigid by construction.)

    Args:
        trajectory: anything with a `pose(t)` giving world_T_object (4, 4).
        name: how errors name it, e.g. "CameraRig.trajectory".
    """
    if not callable(getattr(trajectory, "pose", None)):
        raise UserError(f"{name} must be a Trajectory (with a pose(t) method), got {trajectory!r}")
    pose = trajectory.pose(0.0)
    rigid_pose(pose.detach() if isinstance(pose, torch.Tensor) else pose, f"{name}.pose(0)")
    return trajectory


@dataclass(frozen=True)
class SceneObject:
    """An object: a mesh in its own frame, an integer id, its trajectory world_T_object(t), and
    optionally a deformation of the mesh in its own frame.

    Attributes:
        name: a label.
        mesh: the geometry in the object frame.
        object_id: id written into `object_id` outputs (>= 0; -1 means sky).
        trajectory: the object's motion; `Static()` for the static world.
        deformation: None (rigid), or a `torchflow.scene.deformation.Deformation` giving the mesh's
            object-frame vertices at any time, before the trajectory places them.
    """

    name: str
    mesh: Mesh
    object_id: int
    trajectory: Trajectory = field(default_factory=Static)
    deformation: Deformation | None = None

    def __post_init__(self):
        if isinstance(self.object_id, bool) or not isinstance(self.object_id, int) or self.object_id < 0:
            raise UserError(
                f"SceneObject {self.name!r}: object_id must be an int >= 0, got {self.object_id!r}"
            )
        check_trajectory(self.trajectory, f"SceneObject {self.name!r}: trajectory")
        check_deformation(
            self.deformation, self.mesh.verts.shape[0], f"SceneObject {self.name!r}: deformation"
        )


CAMERAS = ("left", "right")


@dataclass(frozen=True)
class CameraRig:
    """The camera: intrinsics and its trajectory world_T_camera(t) (OpenCV camera axes), mono or stereo.

    Attributes:
        intrinsics: the camera (of both cameras of a stereo rig).
        trajectory: world_T_camera(t) of the (left) camera.
        baseline: None for a mono rig, else the distance in metres (> 0) of a rectified right camera at
            +baseline along the left camera's x axis, with the same intrinsics and orientation.
    """

    intrinsics: Intrinsics
    trajectory: Trajectory
    baseline: float | None = None

    def __post_init__(self):
        check_trajectory(self.trajectory, "CameraRig.trajectory")
        value = self.baseline
        if value is None:
            return
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value < math.inf:
            raise UserError(
                f"CameraRig.baseline must be None (mono) or a positive finite number of metres, got {value!r}"
            )
        object.__setattr__(self, "baseline", float(value))

    @property
    def stereo(self) -> bool:
        return self.baseline is not None

    def left_T_camera(self, camera: str = "left") -> torch.Tensor:
        """(4, 4) float64 left_T_camera of `camera` ("left": the identity; "right": a shift by +baseline
        along x)."""
        if camera not in CAMERAS:
            raise UserError(f"camera must be one of {CAMERAS}, got {camera!r}")
        pose = torch.eye(4, dtype=torch.float64)
        if camera == "right":
            if self.baseline is None:
                raise UserError(
                    "camera='right' needs a stereo rig, but CameraRig.baseline is None (give the rig a "
                    "baseline in metres)"
                )
            pose[0, 3] = self.baseline
        return pose


@dataclass(frozen=True)
class Scene:
    """Objects, a camera, a frame rate, a number of frames, and the textures and light of the images.

    Attributes:
        objects: the rigid objects.
        camera: the camera rig.
        num_frames: frames 0 .. num_frames - 1, frame k at time k / fps.
        fps: frames per second (> 0).
        name: a label, e.g. the paper sequence name.
        meta: free-form facts about the scene (speed, texture, ...).
        textures: {material id: `torchflow.scene.textures.Texture`}, the texture of every material the
            images show (presets put the procedural textures of `torchflow.scene.textures` here, scene
            files their own images over those).
        lighting: the sun, ambient light and sky gradient of the images.
        factors: image-formation factors beyond the paper's world (`torchflow.scene.factors`: motion
            blur, fog, materials, shadows, a light change, the sensor); all off by default, and none
            changes the ground truth.
    """

    objects: tuple[SceneObject, ...]
    camera: CameraRig
    num_frames: int
    fps: float = 24.0
    name: str = ""
    meta: dict = field(default_factory=dict)
    textures: dict = field(default_factory=dict)
    lighting: Lighting = field(default_factory=Lighting)
    factors: Factors = field(default_factory=Factors)

    def __post_init__(self):
        object.__setattr__(self, "objects", tuple(self.objects))
        if isinstance(self.num_frames, bool) or not isinstance(self.num_frames, int) or self.num_frames < 1:
            raise UserError(f"Scene.num_frames must be an int >= 1, got {self.num_frames!r}")
        if not (self.fps > 0 and self.fps < float("inf")):
            raise UserError(f"Scene.fps must be a positive number, got {self.fps!r}")
        ids = [o.object_id for o in self.objects]
        if len(set(ids)) != len(ids):
            raise UserError(f"Scene object ids must be unique, got {ids}")

    # --- time -------------------------------------------------------------------------------------
    def time(self, frame: float) -> float:
        """Time in seconds of a frame, frame / fps.

        Args:
            frame: a frame index 0 .. num_frames - 1, or any real-valued frame in [-0.5, num_frames - 0.5]
                (an instant between frames; the half frame beyond the first and last frames holds any
                shutter centred on them, `torchflow.scene.factors.MotionBlur`).

        Raises:
            UserError: `frame` is not a real number or lies outside [-0.5, num_frames - 0.5].
        """
        last = self.num_frames - 1
        if isinstance(frame, bool) or not isinstance(frame, numbers.Real) or not -0.5 <= frame <= last + 0.5:
            raise UserError(
                f"frame must be a frame in [0, {last}] or a real-valued time in frames in "
                f"[-0.5, {last + 0.5}] for scene {self.name!r}, got {frame!r}"
            )
        return (frame if isinstance(frame, int) else float(frame)) / self.fps

    @property
    def intrinsics(self) -> Intrinsics:
        return self.camera.intrinsics

    @property
    def baseline(self) -> float | None:
        """The stereo baseline in metres, None for a mono camera (`CameraRig.baseline`)."""
        return self.camera.baseline

    def camera_pose(self, frame: float, camera: str = "left") -> torch.Tensor:
        """world_T_camera (4, 4) float64 at a frame, of the "left" camera (a mono rig's one) or "right".

        `frame` may be real-valued (`time`): `camera_pose(2.5)` is the pose on the camera's trajectory at
        time 2.5 / fps, halfway in time between frames 2 and 3."""
        left_T_camera = self.camera.left_T_camera(camera)
        world_T_left = self.camera.trajectory.pose(self.time(frame))
        return world_T_left if camera == "left" else world_T_left @ left_T_camera

    def object_poses(self, frame: float) -> torch.Tensor:
        """(O, 4, 4) float64 world_T_object of every object at a frame (real-valued too, `time`)."""
        t = self.time(frame)
        if not self.objects:
            return torch.zeros(0, 4, 4, dtype=torch.float64)
        return torch.stack([o.trajectory.pose(t) for o in self.objects])

    @property
    def moving_objects(self) -> bool:
        """Whether any object moves or deforms (a static scene skips object motion entirely)."""
        return any(o.trajectory.moving or o.deformation is not None for o in self.objects)

    @property
    def deforming(self) -> bool:
        """Whether any object has a deformation."""
        return any(o.deformation is not None for o in self.objects)

    def object_verts(self, frame: float) -> torch.Tensor:
        """(V, 3) float64 object-frame vertices of every object at a frame (real-valued too, `time`):
        `geometry.verts` itself when no object deforms, else a copy with each deforming object's
        vertices where its deformation puts them.

        Raises:
            UserError: a deformation gives vertices of the wrong shape, or NaN or Inf.
        """
        geometry = self.geometry
        if not self.deforming:
            return geometry.verts
        t = self.time(frame)
        verts = geometry.verts.clone()
        bounds = geometry.vert_bounds.tolist()
        for slot, obj in enumerate(self.objects):
            if obj.deformation is None:
                continue
            moved = torch.as_tensor(obj.deformation.verts(t, obj.mesh.verts), dtype=torch.float64)
            if moved.shape != obj.mesh.verts.shape or not bool(torch.isfinite(moved).all()):
                raise UserError(
                    f"SceneObject {obj.name!r}: its deformation gave vertices of shape {tuple(moved.shape)} "
                    f"at t = {t} s (the mesh has {tuple(obj.mesh.verts.shape)}), or NaN or Inf"
                )
            verts[bounds[slot] : bounds[slot + 1]] = moved
        return verts

    # --- geometry -----------------------------------------------------------------------------------
    @cached_property
    def geometry(self) -> SceneGeometry:
        """All meshes packed into one array set (built once per scene)."""
        return SceneGeometry.pack(self.objects)

    def camera_T_objects(self, frame: float) -> torch.Tensor:
        """(O, 4, 4) float64 camera_T_object of every object at a frame (real-valued too), in float64."""
        camera_T_world = transforms.inverse(self.camera_pose(frame))
        return camera_T_world @ self.object_poses(frame)

    def world_triangles(self, frame: float):
        """World-space geometry at a frame (real-valued too, `time`), deformed objects as their
        deformation puts them, as plain tensors for checking with any other tool. The faces are the same
        at every frame.

        Returns:
            verts (N, 3) float64, faces (F, 3) int64, face_object (F,) int64 (object ids).
        """
        g = self.geometry
        return g.to_camera(self.object_poses(frame), self.object_verts(frame)), g.faces, g.face_object

    def with_factors(self, **changes) -> Scene:
        """The same scene with some factors replaced by name (`Factors.replaced`), e.g. fog=Fog(0.02)."""
        return replace(self, factors=self.factors.replaced(**changes))

    def with_intrinsics(self, intrinsics: Intrinsics) -> Scene:
        """The same scene seen through other intrinsics (e.g. rescaled to another image size)."""
        return replace(self, camera=replace(self.camera, intrinsics=intrinsics))

    def with_baseline(self, baseline: float | None) -> Scene:
        """The same scene seen by a stereo rig of this baseline in metres (None: mono)."""
        return replace(self, camera=replace(self.camera, baseline=baseline))

    def translated(self, offset) -> Scene:
        """The whole scene and camera path shifted by a world offset (3,): the images must not change."""
        objects = tuple(replace(o, trajectory=o.trajectory.translated(offset)) for o in self.objects)
        camera = replace(self.camera, trajectory=self.camera.trajectory.translated(offset))
        return replace(self, objects=objects, camera=camera)


@dataclass(frozen=True)
class SceneGeometry:
    """The meshes of all objects packed together.

    Attributes:
        verts: (V, 3) float64 object-frame vertices, each in its own object's frame.
        faces: (F, 3) int64 into verts.
        uv: (V, 2) float64.
        face_material: (F,) int64.
        face_class: (F,) int64 semantic class of each face (`Mesh.face_class`).
        face_solid: (F,) int64 solid id of each face (`Mesh.face_solid`), distinct across objects; -1 open.
        face_object: (F,) int64 object id of each face.
        face_slot: (F,) int64 index of each face's object in `Scene.objects`.
        vert_slot: (V,) int64 index of each vertex's object in `Scene.objects`.
        slot_ids: (O,) int64 object id of each object.
        vert_bounds: (O + 1,) int64; object k owns vertices vert_bounds[k] .. vert_bounds[k + 1] - 1.
        vertex_colour: (V, 3) float64 linear RGB multiplier of the texture per vertex (`Mesh.vertex_colour`,
            white for a mesh without), None where no mesh has any.
        face_nonrigid: (F,) bool, True for the faces of deforming objects that do not move rigidly
            (`Deformation.face_rigid`), None where no object deforms.
        face_part: (F,) int64, the rigid part of each face within its object (`Deformation.face_part`: -1
            moving with the object, -2 deforming), None where no object has parts.
    """

    verts: torch.Tensor
    faces: torch.Tensor
    uv: torch.Tensor
    face_material: torch.Tensor
    face_class: torch.Tensor
    face_solid: torch.Tensor
    face_object: torch.Tensor
    face_slot: torch.Tensor
    vert_slot: torch.Tensor
    slot_ids: torch.Tensor
    vert_bounds: torch.Tensor
    vertex_colour: torch.Tensor | None = None
    face_nonrigid: torch.Tensor | None = None
    face_part: torch.Tensor | None = None

    @staticmethod
    def pack(objects) -> SceneGeometry:
        if not objects:
            empty = torch.zeros(0, dtype=torch.int64)
            return SceneGeometry(
                torch.zeros(0, 3, dtype=torch.float64),
                torch.zeros(0, 3, dtype=torch.int64),
                torch.zeros(0, 2, dtype=torch.float64),
                empty,
                empty,
                empty,
                empty,
                empty,
                empty,
                empty,
                torch.zeros(1, dtype=torch.int64),
            )
        mesh = Mesh.concatenate([_solid_mesh(o) for o in objects])
        face_counts = torch.tensor([o.mesh.num_faces for o in objects])
        vert_counts = torch.tensor([o.mesh.verts.shape[0] for o in objects])
        slots = torch.arange(len(objects))
        slot_ids = torch.tensor([o.object_id for o in objects], dtype=torch.int64)
        face_slot = slots.repeat_interleave(face_counts)
        return SceneGeometry(
            verts=mesh.verts,
            faces=mesh.faces,
            uv=mesh.uv,
            face_material=mesh.face_material,
            face_class=mesh.face_class,
            face_solid=mesh.face_solid,
            face_object=slot_ids[face_slot],
            face_slot=face_slot,
            vert_slot=slots.repeat_interleave(vert_counts),
            slot_ids=slot_ids,
            vert_bounds=torch.cat((torch.zeros(1, dtype=torch.int64), vert_counts.cumsum(0))),
            vertex_colour=mesh.vertex_colour,
            face_nonrigid=_face_nonrigid(objects),
            face_part=face_parts(objects),
        )

    def solids(self, camera_T_objects: torch.Tensor) -> torch.Tensor:
        """`face_solid` for a view with these (O, 4, 4) transforms: -1 for the faces of an object whose
        transform mirrors (det < 0 turns its front faces inward, so they no longer bound a solid)."""
        if self.face_solid.numel() == 0 or int(self.face_solid.max()) < 0:
            return self.face_solid
        mirrored = torch.linalg.det(camera_T_objects[:, :3, :3].to(torch.float64)) <= 0
        if not bool(mirrored.any()):
            return self.face_solid
        return torch.where(mirrored.index_select(0, self.face_slot), -1, self.face_solid)

    def to_camera(self, camera_T_objects: torch.Tensor, verts: torch.Tensor | None = None) -> torch.Tensor:
        """Object-frame vertices ((V, 3) float64, default `verts`; `Scene.object_verts` for a frame of a
        deforming scene) moved by their own object's transform ((O, 4, 4) float64), in float64."""
        verts = self.verts if verts is None else verts
        out = torch.empty_like(verts)
        bounds = self.vert_bounds.tolist()
        for slot, (a, b) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
            out[a:b] = transforms.apply(camera_T_objects[slot], verts[a:b])
        return out


def _solid_mesh(obj: SceneObject) -> Mesh:
    """The object's mesh, with the solids its deformation does not keep closed made open (-1)."""
    mesh, deformation = obj.mesh, obj.deformation
    if deformation is None:
        return mesh
    return replace(mesh, face_solid=deformation.face_solid(mesh.faces, mesh.face_solid))


def _face_nonrigid(objects) -> torch.Tensor | None:
    """(F,) bool over the packed faces: the faces of deforming objects that do not move rigidly."""
    if all(o.deformation is None for o in objects):
        return None
    return torch.cat(
        [
            torch.zeros(o.mesh.num_faces, dtype=torch.bool)
            if o.deformation is None
            else ~o.deformation.face_rigid(o.mesh.faces).to(torch.bool)
            for o in objects
        ]
    )
