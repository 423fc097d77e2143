"""One frame of a scene seen from its camera: the object every stage that renders a frame reads.

`FrameView.of(scene, frame)` composes every transform in float64 relative to the camera and casts the
camera-space vertices once; ground truth, images, the benchmarks and the demo all take the view, and its
Fragments are rasterised on first use and kept, so a frame is rasterised once however many stages read
it. A supersampled image asks for `fragments(k)`, the same triangles through the camera scaled k times.
The right camera of a stereo rig is a view of its own, `FrameView.of(scene, frame, camera="right")`.
A view is the one camera-space model of a frame: whatever needs a frame's camera-space triangles (ground
truth, images, benchmarks, tests) reads `FrameView.of(scene, frame).verts`.
A frame may be real-valued: `FrameView.of(scene, 2.5)` sees every object and the camera where their
trajectories put them at time 2.5 / fps, between frames 2 and 3 (a sub-frame sample of a blurred image).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import torch

from torchflow.arguments import NEAR
from torchflow.camera import Intrinsics
from torchflow.errors import UserError
from torchflow.raster import Fragments, rasterize
from torchflow.scene import transforms
from torchflow.scene.scene import Scene, SceneGeometry
from torchflow.scene.trajectory import rigid_pose

__all__ = ["FrameView", "RasterCache"]


class RasterCache:
    """What a view has rasterised of itself: its Fragments per supersampling factor, made on first use.

    A `FrameView` is frozen in what it shows (its scene, frame, vertices, camera); this is its one mutable
    part, and it only ever holds values that follow from the frozen fields, so a view reads the same
    whatever its cache holds. Threads that ask for the same factor at once share one raster; a raster at
    one factor never waits for one at another.
    """

    def __init__(self):
        self._fragments: dict[int, Fragments] = {}
        self._locks: dict[int, threading.Lock] = {}

    def get(self, supersample: int, build) -> Fragments:
        """The Fragments at `supersample`, from `build()` on first use."""
        # setdefault is one step under the interpreter's lock, so threads asking at once get the same lock
        with self._locks.setdefault(supersample, threading.Lock()):
            held = self._fragments.get(supersample)
            if held is None:
                held = self._fragments[supersample] = build()
            return held

    def __contains__(self, supersample: int) -> bool:
        return supersample in self._fragments

    def clear(self) -> None:
        """Drop every raster (the next `FrameView.fragments` call rasterises again, to the same bits)."""
        self._fragments.clear()


@dataclass(frozen=True, eq=False)
class FrameView:
    """The camera-space triangles of one frame, with everything per face that rendering reads.

    Attributes:
        scene: the scene the view was made from (its textures and lighting are the images' defaults).
        frame: the frame the view shows, an int or a real-valued time in frames (`Scene.time`).
        verts: (V, 3) camera-space vertices in the view's dtype and device, composed in float64 and then
            cast; differentiable in `world_T_camera` when that requires grad.
        faces: (F, 3) int64 on the view's device.
        face_slot: (F,) int64 index of each face's object in `scene.objects` (which motion moves it).
        face_object: (F,) int64 object id of each face (`SceneObject.object_id`); the rasteriser copies it
            into `Fragments.object_id`, so the view's Fragments hold object ids, as every Fragments do.
        face_solid: (F,) int64 closed-surface id per face (-1 open, and for objects whose transform
            mirrors), for the rasteriser's back-face skipping.
        world_T_camera: (4, 4) float64 camera pose (OpenCV camera axes).
        camera_T_objects: (O, 4, 4) float64 camera_T_object of every object, composed in float64.
        intrinsics: the camera at the final image size.
        near: near plane of the camera.
        camera: "left" (the camera of a mono rig) or "right" (a stereo rig's right camera).
        rasters: the view's `RasterCache` (the Fragments it has rasterised; not part of what it shows).
    """

    scene: Scene
    frame: float
    verts: torch.Tensor
    faces: torch.Tensor
    face_slot: torch.Tensor
    face_object: torch.Tensor
    face_solid: torch.Tensor
    world_T_camera: torch.Tensor
    camera_T_objects: torch.Tensor
    intrinsics: Intrinsics
    near: float = NEAR
    camera: str = "left"
    rasters: RasterCache = field(default_factory=RasterCache, init=False, repr=False)

    @classmethod
    def of(
        cls,
        scene: Scene,
        frame: float,
        *,
        dtype: torch.dtype = torch.float32,
        device=None,
        near: float = NEAR,
        camera_pose: torch.Tensor | None = None,
        camera: str = "left",
    ) -> FrameView:
        """The view of `frame` of `scene` from its left (a mono rig's only) or right camera.

        Args:
            scene: the scene.
            frame: a frame in [0, scene.num_frames - 1], or a real-valued time in frames in
                [-0.5, scene.num_frames - 0.5] (`Scene.time`; frame k is at k / scene.fps seconds).
            dtype: float32 or float64, of the camera-space vertices (and so of everything rendered).
            device: where to render (default CPU).
            near: near plane.
            camera_pose: optional (4, 4) world_T_camera replacing `scene.camera_pose(frame)`; it may
                require grad, and then the vertices are differentiable in it. The objects stay where the
                scene puts them at `frame`. It is the left camera's pose whichever `camera` is viewed.
            camera: "left" or "right"; the right camera (a stereo rig only) is world_T_camera ·
                left_T_right, left_T_right the shift by +baseline along x, composed in float64.
        """
        if dtype not in (torch.float32, torch.float64):
            raise UserError(f"dtype must be torch.float32 or torch.float64, got {dtype!r}")
        if not (near > 0 and near < float("inf")):
            raise UserError(f"near must be a positive finite number, got {near!r}")
        device = torch.device("cpu") if device is None else torch.device(device)
        left_T_camera = scene.camera.left_T_camera(camera)  # checks the camera
        if camera_pose is None:
            world_T_camera = scene.camera_pose(frame, camera)
        else:
            _check_pose(camera_pose)
            scene.time(frame)  # checks the frame
            world_T_camera = camera_pose.to(torch.float64).cpu()
            if camera != "left":
                world_T_camera = world_T_camera @ left_T_camera
        object_poses = scene.object_poses(frame)
        if not bool(torch.isfinite(world_T_camera.detach()).all()) or not bool(
            torch.isfinite(object_poses).all()
        ):
            raise UserError(
                f"scene {scene.name!r}: a trajectory gives a NaN or Inf pose at frame {frame} "
                "(the camera's or an object's)"
            )
        camera_T_objects = transforms.inverse(world_T_camera) @ object_poses
        geometry = scene.geometry
        return cls(
            scene=scene,
            frame=frame,
            verts=geometry.to_camera(camera_T_objects, scene.object_verts(frame)).to(
                dtype=dtype, device=device
            ),
            faces=geometry.faces.to(device),
            face_slot=geometry.face_slot.to(device),
            face_object=geometry.face_object.to(device),
            face_solid=geometry.solids(camera_T_objects.detach()).to(device),
            world_T_camera=world_T_camera,
            camera_T_objects=camera_T_objects,
            intrinsics=scene.intrinsics,
            near=near,
            camera=camera,
        )

    @property
    def geometry(self) -> SceneGeometry:
        """The scene's packed meshes (uv, materials, object ids and slots of the faces and vertices)."""
        return self.scene.geometry

    @property
    def dtype(self) -> torch.dtype:
        return self.verts.dtype

    @property
    def device(self) -> torch.device:
        return self.verts.device

    @property
    def camera_T_world(self) -> torch.Tensor:
        """(4, 4) float64, the inverse of `world_T_camera`."""
        return transforms.inverse(self.world_T_camera)

    def intrinsics_at(self, supersample: int = 1) -> Intrinsics:
        """The camera scaled to `supersample` times the final resolution."""
        if supersample == 1:
            return self.intrinsics
        cam = self.intrinsics
        return cam.scaled((cam.height * supersample, cam.width * supersample))

    def fragments(self, supersample: int = 1) -> Fragments:
        """The view's Fragments at `supersample` times the final resolution, rasterised on first use.

        Their `object_id` holds the object ids of `face_object`. Fragments of a view whose vertices
        require grad are not kept (each call builds its own graph); the others are kept in `rasters`.
        """
        if self.verts.requires_grad:
            return self._rasterize(supersample)
        return self.rasters.get(supersample, lambda: self._rasterize(supersample))

    def object_slots(self, supersample: int = 1) -> torch.Tensor:
        """(H, W) int64 index into `scene.objects` of the object seen at each pixel centre of
        `fragments(supersample)`, -1 where no surface (the slot of `face_slot`, for object motion)."""
        face_id = self.fragments(supersample).face_id[0]
        table = torch.cat((self.face_slot.new_full((1,), -1), self.face_slot))
        return table.index_select(0, (face_id + 1).view(-1)).view(face_id.shape)

    def _rasterize(self, supersample: int) -> Fragments:
        return rasterize(
            self.verts,
            self.faces,
            self.intrinsics_at(supersample),
            near=self.near,
            face_object=self.face_object,
            face_solid=self.face_solid,
        )


def _check_pose(pose) -> None:
    if (
        not isinstance(pose, torch.Tensor)
        or pose.shape != (4, 4)
        or not pose.is_floating_point()
        or not bool(torch.isfinite(pose.detach()).all())
    ):
        found = tuple(pose.shape) if isinstance(pose, torch.Tensor) else pose
        raise UserError(f"camera_pose must be a finite float (4, 4) world_T_camera, got {found!r}")
    rigid_pose(pose.detach(), "camera_pose")  # a zero or scaled rotation is no camera pose
