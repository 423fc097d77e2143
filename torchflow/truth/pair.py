"""`render_pair`: the ground truth (and images) between `frame` and `frame + step` of a scene.

Both frames are read as `torchflow.view.FrameView`s, made once each; every output is computed from them
(the flow from the first view's Fragments, the occlusion test against the second's, images from the same
Fragments where the image resolution allows), and only what is asked for is computed: without a mask
the second frame is never rasterised, without images nothing is textured, and a stereo rig's right
camera is viewed only for the outputs that need it (its mask and its images), one raster per frame.

A step k > 1 pairs `frame` with `frame + k` directly: each point is moved along its own object's
trajectory from one instant to the other (one rigid transform per object, as for k = 1), never by chaining
one-frame flows, so the flow of a step carries no error accumulated over the frames between. Images of a
scene with motion blur on (`torchflow.scene.factors.MotionBlur`) are averaged over the shutter
(`torchflow.render.motion_blur`), then pass through the light's colour, fog, exposure and sensor
(`torchflow.render.formation`); the ground truth is the same with any of them on or off.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor

import torch

from torchflow.errors import UserError
from torchflow.render import DEFAULT_BLUR_SIGMA, DEFAULT_SUPERSAMPLE, DEFAULT_SUPERSAMPLE_MODE, render_image
from torchflow.render.formation import factor_images
from torchflow.render.motion_blur import motion_blurred_image
from torchflow.render.shadows import sun_shadow_map
from torchflow.scene.lighting import Lighting
from torchflow.scene.scene import Scene
from torchflow.truth import stereo
from torchflow.truth.flow import object_motions, point_flow
from torchflow.truth.semantics import class_map, object_metadata
from torchflow.view import FrameView

__all__ = [
    "DEFAULT_OUTPUTS",
    "MOTION_3D_OUTPUTS",
    "OUTPUTS",
    "STEREO_OUTPUTS",
    "render_pair",
    "render_sequence",
]

STEREO_OUTPUTS = frozenset(
    {
        "disparity",
        "disparity_next",
        "disparity_mask",
        "disparity_valid",
        "image_right1",
        "image_right2",
        "image_right1_linear",
        "image_right2_linear",
    }
)
"""The outputs that need the right camera of a stereo rig."""
MOTION_3D_OUTPUTS = frozenset(
    {"depth_next", "points", "scene_flow", "scene_flow_backward", "class_id", "objects"}
)
"""3D motion, classes and object metadata: outputs of one camera beyond the flow and its masks."""
OUTPUTS = (
    frozenset(
        {
            "flow",
            "mask",
            "valid",
            "flow_backward",
            "mask_backward",
            "valid_backward",
            "depth",
            "object_id",
            "face_id",
            "image1",
            "image2",
            "image1_linear",
            "image2_linear",
        }
    )
    | MOTION_3D_OUTPUTS
    | STEREO_OUTPUTS
)
DEFAULT_OUTPUTS = ("flow", "mask", "valid")
_DEFAULTS = dict(
    dtype=torch.float32,
    device=None,
    near=0.05,
    occlusion_tolerance=1e-3,
    supersample=DEFAULT_SUPERSAMPLE,
    supersample_mode=DEFAULT_SUPERSAMPLE_MODE,
    blur_sigma=None,
    textures=None,
    lighting=None,
)
_OPTIONS = frozenset(_DEFAULTS)
# image outputs: the frame (0: t, 1: t + step) and camera of each
_IMAGES = (
    ("image1", 0, "left"),
    ("image2", 1, "left"),
    ("image_right1", 0, "right"),
    ("image_right2", 1, "right"),
)
_LINEAR_IMAGES = tuple((key + "_linear", k, camera) for key, k, camera in _IMAGES)
_IMAGE_OUTPUTS = frozenset(key for key, _, _ in _IMAGES + _LINEAR_IMAGES)
_PREFETCH_THREAD = "torchflow-images"
_END = object()  # the end of the frames
# flow, mask, valid, scene flow, disparity of the moved point; source and destination (0: t, 1: t + step)
_DIRECTIONS = (
    ("flow", "mask", "valid", "scene_flow", "disparity_next", 0, 1),
    ("flow_backward", "mask_backward", "valid_backward", "scene_flow_backward", None, 1, 0),
)
# the outputs that read the 1× raster of a left view, and of a right view
_VIEW_RASTERS = {
    "left": OUTPUTS - _IMAGE_OUTPUTS - {"objects"},
    "right": frozenset({"disparity_mask", "disparity_valid"}),
}


def render_pair(
    scene: Scene,
    frame: int,
    *,
    step: int = 1,
    outputs=DEFAULT_OUTPUTS,
    dtype: torch.dtype = torch.float32,
    device=None,
    near: float = 0.05,
    occlusion_tolerance: float = 1e-3,
    supersample: int = DEFAULT_SUPERSAMPLE,
    supersample_mode: str = DEFAULT_SUPERSAMPLE_MODE,
    blur_sigma: float | None = None,
    textures: dict | None = None,
    lighting: Lighting | None = None,
) -> dict:
    """Ground truth between `frame` and `frame + step` of a scene.

    Args:
        scene: the scene.
        frame: first frame of the pair, in [0, num_frames - 1 - step].
        step: the pair's second frame is `frame + step` (an int >= 1; default 1, consecutive frames);
            every output goes from one frame to the other directly (module docstring).
        outputs: names to compute, from `torchflow.truth.OUTPUTS`; only these are computed.
        dtype: float32 or float64 for every floating output except the images (float32).
        device: where to render (default CPU).
        near: near plane of the camera.
        occlusion_tolerance: relative depth margin of the occlusion test (`torchflow.truth.occlusion`).
        supersample: images only: k in (1, 2, 4), rendered at k× resolution and box-filtered
            (`torchflow.render`); the flow stays at the final pixel centres. Default 2: with the
            default blur it keeps the back-warp NRMSE of every paper pair below the paper's.
        supersample_mode: images only: "adaptive" (the default: k × k samples only where a pixel's
            footprint changes surface) or "full" (the whole frame at k×); see `torchflow.render`.
        blur_sigma: images only: Gaussian anti-aliasing filter in pixels (default
            `torchflow.render.DEFAULT_BLUR_SIGMA`; 0 for none).
        textures: images only: {material id: Texture or MipTexture}; default the scene's own textures.
        lighting: images only: a `torchflow.scene.lighting.Lighting`; default the scene's.

    Without "mask", "valid" or "scene_flow" (or their backward twins) no second raster is made and
    occlusion is not tested: "flow" is then NaN on sky, behind the camera and leaving the image, and
    carries the true motion of points that are hidden at the other frame. The outputs of
    `torchflow.truth.STEREO_OUTPUTS` need a stereo rig (`scene.baseline`, metres); of them only
    "disparity_mask", "disparity_valid" and the right images view the right camera (one raster of each
    frame they need). Every frame below is a left-camera frame (the camera of a mono rig) unless it says
    right; B is the baseline, fx the focal length in pixels.

    Returns:
        A dict with the requested entries:
            "flow", "flow_backward": (2, H, W) dtype, channel 0 = u (right), 1 = v (down), in pixels;
                forward from `frame` to `frame + step`, backward from `frame + step` to `frame`; NaN where the
                mask is not 0.
            "mask", "mask_backward": (H, W) uint8 codes (`torchflow.truth.flow`: 0 valid, 1 sky,
                2 leaves the image, 3 occluded, 4 behind the camera).
            "valid", "valid_backward": (H, W) bool, mask == 0.
            "depth": (H, W) camera z of `frame` (+inf on sky); "object_id", "face_id": (H, W) int64 (-1 sky).
            "depth_next": (H, W) dtype camera z of `frame + step` on its own pixel grid (+inf on sky).
            "points": (3, H, W) dtype the point X (x, y, z) seen at each pixel in the camera of `frame`
                (metres; NaN on sky).
            "scene_flow": (3, H, W) dtype X' - X, X' the same physical point at `frame + step` in the camera
                of `frame + step` (projecting X' gives the pixel plus "flow"); NaN where "mask" is not 0.
            "scene_flow_backward": (3, H, W) dtype the same from `frame + step` (its pixel grid and camera) to
                `frame`; NaN where "mask_backward" is not 0.
            "disparity": (H, W) dtype fx · B / z at `frame` on the left pixel grid, pixels; NaN on sky
                (defined also where the right camera does not see the point: see "disparity_mask").
            "disparity_next": (H, W) dtype fx · B / z' of the same point at `frame + step` (z' of X'), on
                the grid of `frame` (KITTI 2015's disp_1); NaN on sky and where X' is behind the camera.
            "disparity_mask": (H, W) uint8 codes of X in the right camera of `frame`: 0 valid, 1 sky,
                2 leaves the right image, 3 occluded in the right view (the ray from the right camera to
                X meets a nearer surface, the rule of "mask"), 4 behind; "disparity_valid": (H, W) bool,
                disparity_mask == 0.
            "image1", "image2": (3, H, W) float32 RGB in [0, 1] of `frame` and `frame + step`;
                "image_right1", "image_right2": the same of the right camera.
            "image1_linear", "image2_linear", "image_right1_linear", "image_right2_linear": (3, H, W)
                float32, the same images before the sensor's tone curve and the clamp (linear, may leave
                [0, 1]; `torchflow.render.formation`); equal to the images when no factor is on.
            "class_id": (H, W) int64 `torchflow.scene.classes.SemanticClass` at each pixel of `frame`
                (0 sky, 1 road, 2 lane marking, 3 sidewalk, 4 building, 5 vehicle, 6 other).
            "objects": per object of `scene.objects` (O of them), `torchflow.truth.semantics.
                object_metadata`: {"id": (O,) int64, "name": list of str, "class_id": (O,) int64,
                "world_T_object": (O, 2, 4, 4) float64 at `frame` and `frame + step`, "camera_T_box":
                (O, 4, 4), "box_size": (O, 3), "box_corners": (O, 8, 3) float64, the object's bounding
                box in the camera of `frame`}.
        and always "intrinsics" (3, 3) float64 K (of both cameras of a stereo rig) and "world_T_camera"
        (2, 4, 4) float64, the poses of `frame` and `frame + step` (of the left camera; the right one's is
        `scene.camera_pose(frame, "right")`).
    """
    frames = _Frames(scene, outputs, dtype, device, near, occlusion_tolerance, supersample, blur_sigma,
                     textures, lighting, step=step, supersample_mode=supersample_mode)  # fmt: skip
    return frames.pair(frame)


def render_sequence(
    scene: Scene, frames=None, *, step: int = 1, outputs=DEFAULT_OUTPUTS, prefetch: bool = False, **options
) -> Iterator[tuple[int, dict]]:
    """The pairs (frame, frame + step) of a scene, each frame rendered once.

    Args:
        scene: the scene.
        frames: first frames of the pairs, each in [0, num_frames - 1 - step] (default every pair, in
            order).
        step: as `render_pair`: each pair is (frame, frame + step).
        outputs, options: as `render_pair` (dtype, device, near, occlusion_tolerance, supersample,
            supersample_mode, blur_sigma, textures, lighting).
        prefetch: form the images in a background thread, the next pair's while this pair's ground truth
            is computed (and while the caller works on the pair it was given), so that two cores share
            a sequence's work. The pairs are the same, and a bad frame raises at its own pair as
            without; `frames` is read one frame ahead of the pair handed out. Torch's intra-op threads
            then serve two threads at once: with few cores, `torch.set_num_threads` of about half the
            cores each avoids oversubscribing them (`torchflow.data.export` does so). On small frames
            (about 320 × 240 and below) one thread is as fast or faster: the two wait on Python's
            global lock.

    Yields:
        (frame, pair) with pair exactly `render_pair(scene, frame, step=step, outputs=outputs,
        **options)`, bit for bit. A frame's view (its rasters) and its image are made once and shared by
        the pair that ends on it and the pair that starts on it, so a run of pairs in frame order costs
        about one frame each.

    Example:
        >>> for frame, pair in render_sequence(scene, outputs=("flow", "valid", "image1", "image2")):
        ...     pass
    """
    unknown = set(options) - _OPTIONS
    if unknown:
        raise TypeError(f"render_sequence got unknown options {sorted(unknown)}")
    _check_step(scene, step)
    frames = range(scene.num_frames - step) if frames is None else frames
    cache = _Frames(scene, outputs, **{**_DEFAULTS, **options}, step=step, shared=True)
    if not prefetch:
        for frame in frames:
            yield frame, cache.pair(frame)
        return
    pool = ThreadPoolExecutor(1, thread_name_prefix=_PREFETCH_THREAD)
    cache.pool = pool
    try:
        frames = iter(frames)
        upcoming = next(frames, _END)
        while upcoming is not _END:
            frame, upcoming = upcoming, next(frames, _END)
            cache.prefetch(frame)
            if upcoming is not _END:
                cache.prefetch(upcoming)
            yield frame, cache.pair(frame)
    finally:
        cache.cancel()
        # a collection in the image thread itself may finalise this generator: it cannot wait for itself
        pool.shutdown(wait=not threading.current_thread().name.startswith(_PREFETCH_THREAD))


class _Frames:
    """The frame views of one request and their images, made on first use; those of the last few frames
    are kept (step + 2 of them: pairs in frame order reach back `step` frames for their first frame)."""

    def __init__(self, scene, outputs, dtype, device, near, occlusion_tolerance, supersample, blur_sigma,
                 textures, lighting, step=1, shared=False,
                 supersample_mode=DEFAULT_SUPERSAMPLE_MODE):  # fmt: skip
        self.scene = scene
        self.step = _check_step(scene, step)
        self.keep = step + 2
        self.shared = shared  # frames serve several pairs: hand out copies of what is kept
        self.outputs = _check_request(scene, outputs, dtype, occlusion_tolerance)
        self.dtype, self.device, self.near, self.tolerance = dtype, device, near, occlusion_tolerance
        self.image_options = dict(
            supersample=supersample,
            supersample_mode=supersample_mode,
            lighting=lighting,
            blur_sigma=DEFAULT_BLUR_SIGMA if blur_sigma is None else blur_sigma,
        )
        self.textures = textures
        self.cameras = 2 if self.outputs & STEREO_OUTPUTS else 1
        self.views: dict = {}
        self.images: dict = {}
        self.shadow_maps: dict = {}
        self.pool: ThreadPoolExecutor | None = None  # where `prefetch` forms images
        self.pending: dict = {}  # (frame, camera) -> Future of the images being formed

    def view(self, frame: int, dtype=None, camera: str = "left") -> FrameView:
        key = (frame, dtype or self.dtype, camera)
        if key not in self.views:
            self.views[key] = FrameView.of(
                self.scene, frame, dtype=key[1], device=self.device, near=self.near, camera=camera
            )
            _forget_oldest(self.views, self.keep * 2 * self.cameras)
        return self.views[key]

    def image(self, frame: int, camera: str = "left", linear: bool = False) -> torch.Tensor:
        key = (frame, camera)
        if key not in self.images:
            pending = self.pending.pop(key, None)
            if pending is not None:
                self.images[key] = pending.result()
            else:
                self.images[key] = self._form(*self._image_inputs(frame, camera))
            _forget_oldest(self.images, self.keep * self.cameras)
        return self.images[key][linear]

    def _image_inputs(self, frame: int, camera: str) -> tuple:
        """What `_form` takes for the image of a frame: its view (images are float32 whatever the ground
        truth's dtype) and the frame's shadow map where the scene's shadows are on (else None)."""
        shadows = self.scene.factors.shadows.on and not self.scene.factors.motion_blur.on
        return self.view(frame, torch.float32, camera), self.shadow_map(frame) if shadows else None

    def _form(self, view: FrameView, shadow_map) -> tuple:
        """The (displayed, linear) image of a view; reads nothing else of this object that changes, so
        it may run in a background thread."""
        if self.scene.factors.motion_blur.on:
            image = motion_blurred_image(view, self.textures, render=render_image, **self.image_options)
        else:
            image = render_image(view, self.textures, shadow_map=shadow_map, **self.image_options)
        # fog, light, exposure and sensor (displayed, linear); the image itself twice when all are off
        return factor_images(image, view, lighting=self.image_options["lighting"])

    def prefetch(self, frame) -> None:
        """Start forming, in `pool`, the images that `pair(frame)` will ask for and that are neither held
        nor started; nothing for a frame that `pair` would refuse (it raises there). The views are made
        here (the calling thread's tables only change here); so is the 1× raster of a view that the
        ground truth also reads, so that the pair does not wait for it."""
        try:
            _check_frame(self.scene, frame, self.step)
        except UserError:
            return
        for key in self._image_keys(frame):
            if key in self.images or key in self.pending:
                continue
            view, shadow_map = self._image_inputs(*key)
            if self.dtype == torch.float32 and self.outputs & _VIEW_RASTERS[key[1]]:
                view.fragments()
            self.pending[key] = self.pool.submit(self._form, view, shadow_map)

    def cancel(self) -> None:
        """Drop the images started and not yet taken (those running finish first)."""
        for pending in self.pending.values():
            pending.cancel()
        self.pending.clear()
        self.pool = None

    def _image_keys(self, frame: int) -> list[tuple[int, str]]:
        """(frame, camera) of every image `pair(frame)` asks for."""
        keys = []
        for key, k, camera in _IMAGES:
            wanted = {key, key + "_linear"} & self.outputs
            if wanted and (frame + k * self.step, camera) not in keys:
                keys.append((frame + k * self.step, camera))
        return keys

    def shadow_map(self, frame: int):
        """The sun's shadow map of a frame, rasterised once from its left view for both cameras."""
        if frame not in self.shadow_maps:
            view = self.view(frame, torch.float32)
            self.shadow_maps[frame] = sun_shadow_map(view, lighting=self.image_options["lighting"])
            _forget_oldest(self.shadow_maps, self.keep)
        return self.shadow_maps[frame]

    def pair(self, frame: int) -> dict:
        _check_frame(self.scene, frame, self.step)
        last = frame + self.step
        views = (self.view(frame), self.view(last))
        result = {
            "intrinsics": self.scene.intrinsics.K,
            "world_T_camera": torch.stack([view.world_T_camera for view in views]),
        }
        result.update(_flows(views, self.outputs, self.scene.moving_objects, self.tolerance))
        kept = _first_frame(views[0], self.outputs)
        if "depth_next" in self.outputs:
            kept["depth_next"] = views[1].fragments().depth[0]
        result.update({key: value.clone() for key, value in kept.items()} if self.shared else kept)
        result.update(_computed(views[0], self.outputs))
        if self.outputs & {"disparity_mask", "disparity_valid"}:
            mask = stereo.right_mask(views[0], self.view(frame, camera="right"), self.tolerance)
            values = {"disparity_mask": mask, "disparity_valid": mask == 0}
            result.update({key: values[key] for key in self.outputs & set(values)})
        if "objects" in self.outputs:
            objects = object_metadata(self.scene, frame, views[0].camera_T_objects)
            if self.step != 1:
                poses = (self.scene.object_poses(frame), self.scene.object_poses(last))
                objects["world_T_object"] = torch.stack(poses, 1)
            result["objects"] = objects
        for key, k, camera in _IMAGES + _LINEAR_IMAGES:
            if key in self.outputs:
                image = self.image(frame + k * self.step, camera, linear=key.endswith("_linear"))
                result[key] = image.clone() if self.shared else image
        return result


def _forget_oldest(held: dict, keep: int) -> None:
    while len(held) > keep:
        del held[next(iter(held))]


def _check_request(scene: Scene, outputs, dtype, occlusion_tolerance) -> set:
    """The requested output names as a set, after checking the arguments of a request."""
    outputs = set(outputs)
    unknown = outputs - OUTPUTS
    if unknown:
        raise UserError(f"outputs has unknown names {sorted(unknown)}; choose from {sorted(OUTPUTS)}")
    if dtype not in (torch.float32, torch.float64):
        raise UserError(f"dtype must be torch.float32 or torch.float64, got {dtype}")
    if not (occlusion_tolerance >= 0 and occlusion_tolerance < 1):
        raise UserError(f"occlusion_tolerance must be in [0, 1), got {occlusion_tolerance!r}")
    if outputs & STEREO_OUTPUTS and scene.baseline is None:
        raise UserError(
            f"outputs {sorted(outputs & STEREO_OUTPUTS)} need a stereo camera, but scene {scene.name!r} is "
            "mono (its CameraRig.baseline is None; e.g. presets.paper_sequence(name, baseline=0.54))"
        )
    return outputs


def _check_step(scene: Scene, step) -> int:
    """`step` checked: an int in [1, num_frames - 1], or a UserError naming it."""
    if not isinstance(step, int) or isinstance(step, bool) or step < 1:
        raise UserError(f"step must be an int >= 1 (the pair is frame, frame + step), got {step!r}")
    if step > scene.num_frames - 1:
        raise UserError(
            f"step {step} passes the last frame {scene.num_frames - 1} of scene {scene.name!r} from every "
            f"frame; choose step <= {scene.num_frames - 1}"
        )
    return step


def _check_frame(scene: Scene, frame, step: int = 1) -> None:
    last = scene.num_frames - 1 - step
    if not isinstance(frame, int) or isinstance(frame, bool) or not 0 <= frame <= last:
        raise UserError(
            f"frame must be an int in [0, {last}] (the pair's first frame, so that frame + step <= "
            f"{scene.num_frames - 1}) for scene {scene.name!r} with {scene.num_frames} frames and step "
            f"{step}, got {frame!r}"
        )


def _flows(views, outputs: set, moving: bool, tolerance: float) -> dict:
    """The requested flows, masks, valid maps, scene flows and moved disparities of both directions."""
    result = {}
    for flow_key, mask_key, valid_key, scene_key, disparity_key, src, dst in _DIRECTIONS:
        wanted = outputs & {flow_key, mask_key, valid_key, scene_key, disparity_key}
        if not wanted:
            continue
        source, target = views[src], views[dst]
        motion = object_motions(source.camera_T_objects, target.camera_T_objects, moving)
        # the destination is rasterised only for the occlusion test of a mask
        masked = wanted & {mask_key, valid_key, scene_key}
        occlusion = (target.fragments(), target.verts, target.faces) if masked else (None,) * 3
        fragments = source.fragments()
        flow, mask, moved = point_flow(
            fragments,
            motion,
            source.intrinsics,
            source.near,
            *occlusion,
            tolerance,
            moved=True,
            face_solid=target.face_solid,
        )
        values = {flow_key: flow, mask_key: mask, valid_key: None if mask is None else mask == 0}
        if scene_key in wanted:
            values[scene_key] = stereo.scene_flow(
                stereo.camera_points(fragments, source.intrinsics), moved, mask
            )
        if disparity_key in wanted:
            surface = fragments.object_id[0] >= 0
            fx, baseline = source.intrinsics.fx, source.scene.baseline
            values[disparity_key] = stereo.moved_disparity(moved, surface, source.near, fx, baseline)
        result.update({key: values[key] for key in wanted})
    return result


def _computed(view: FrameView, outputs: set) -> dict:
    """Points, disparity and the class map of the first frame, where asked for (new tensors each)."""
    result = {}
    if "points" in outputs:
        result["points"] = stereo.camera_points(view.fragments(), view.intrinsics)
    if "disparity" in outputs:
        result["disparity"] = stereo.disparity(
            view.fragments().depth[0], view.intrinsics.fx, view.scene.baseline
        )
    if "class_id" in outputs:
        result["class_id"] = class_map(view)
    return result


def _first_frame(view: FrameView, outputs: set) -> dict:
    """Depth, face ids and object ids of the first frame (views of its Fragments), where asked for."""
    result = {}
    fragments = view.fragments() if outputs & {"depth", "face_id", "object_id"} else None
    if "depth" in outputs:
        result["depth"] = fragments.depth[0]
    if "face_id" in outputs:
        result["face_id"] = fragments.face_id[0]
    if "object_id" in outputs:
        slot = fragments.object_id[0]
        slot_ids = view.geometry.slot_ids.to(view.device)
        table = torch.cat((slot_ids.new_full((1,), -1), slot_ids))  # entry 0: sky
        result["object_id"] = table.index_select(0, (slot + 1).view(-1)).view(slot.shape)
    return result
