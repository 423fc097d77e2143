"""`render_pair`: the ground truth (and images) between `frame` and `frame + step` of a scene.

Both frames are read as `torchflow.view.FrameView`s, made once each; every output is computed from them
(the flow from the first view's Fragments, the occlusion test against the second's, images from the same
Fragments where the image resolution allows), and only what is asked for is computed: without a mask
the second frame is never rasterised, without images nothing is textured, and a stereo rig's right
camera is viewed only for the outputs that need it (its mask and its images), one raster per frame.

A step k > 1 pairs `frame` with `frame + k` directly: each point is moved along its own object's
trajectory from one instant to the other (one rigid transform per object, as for k = 1; a point of a
deforming object with its face's vertices at the other instant, `torchflow.truth.flow`), never by
chaining one-frame flows, so the flow of a step carries no error accumulated over the frames between.
Images of a scene with motion blur on (`torchflow.scene.factors.MotionBlur`) are averaged over the
shutter (`torchflow.render.motion_blur`), then pass through the light's colour, fog, exposure and sensor
(`torchflow.render.formation`); the ground truth is the same with any of them on or off.

The names of the outputs and what each needs are the table of `torchflow.truth.outputs`; the options
of a request and its step and frame rules are `torchflow.truth.request`'s; the frames' views and images
are kept, and prefetched, by `torchflow.truth.frames.FrameCache`. This module assembles a pair's outputs.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor

import torch

from torchflow.scene.scene import Scene
from torchflow.truth import stereo
from torchflow.truth.flow import object_motions, point_flow
from torchflow.truth.frames import IMAGE_SOURCES, FrameCache
from torchflow.truth.outputs import check_outputs
from torchflow.truth.request import PairOptions, check_pair_frame, check_pair_step
from torchflow.truth.semantics import class_map, nonrigid_map, object_metadata
from torchflow.view import FrameView

__all__ = ["DEFAULT_OUTPUTS", "render_pair", "render_sequence"]

DEFAULT_OUTPUTS = ("flow", "mask", "valid")
"""What `render_pair` computes unless asked for other outputs."""
_PREFETCH_THREAD = "torchflow-images"
_END = object()  # the end of the frames
# flow, mask, valid, scene flow, disparity of the moved point, unmasked flow; source and destination
# (0: t, 1: t + step)
_DIRECTIONS = (
    ("flow", "mask", "valid", "scene_flow", "disparity_next", "flow_all", 0, 1),
    ("flow_backward", "mask_backward", "valid_backward", "scene_flow_backward", None, None, 1, 0),
)


def render_pair(scene: Scene, frame: int, *, step: int = 1, outputs=DEFAULT_OUTPUTS, **options) -> dict:
    """Ground truth between `frame` and `frame + step` of a scene.

    Args:
        scene: the scene.
        frame: first frame of the pair, in [0, num_frames - 1 - step].
        step: the pair's second frame is `frame + step` (an int >= 1; default 1, consecutive frames);
            every output goes from one frame to the other directly (module docstring).
        outputs: names to compute, from `torchflow.truth.OUTPUTS` (the table of
            `torchflow.truth.outputs`); only these are computed.
        **options: the `torchflow.truth.request.PairOptions` fields, each defaulting to PairOptions's:
            dtype, device, near, occlusion_tolerance, supersample, supersample_mode, filter_sigma (the
            anti-aliasing filter; `blur_sigma=`, its old name, is taken for one release with a
            DeprecationWarning), textures and lighting.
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
            "flow_all": (2, H, W) dtype, the forward flow with the true motion of every surface point in
                front of the camera at `frame + step` (mask codes 0, 2 and 3: hidden and leaving points
                too, as Spring scores its unmatched pixels); NaN on sky and behind the camera (codes 1
                and 4); equal to "flow" where the mask is 0. It needs no occlusion test.
            "depth": (H, W) camera z of `frame` (+inf on sky); "object_id", "face_id": (H, W) int64 (-1 sky).
            "nonrigid": (H, W) bool, True where the surface seen at `frame` is a face of a deforming object
                that does not move rigidly (`SceneGeometry.face_nonrigid`; a rigid part moving on its
                parent is rigid); False on rigid surfaces and sky.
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
                (Cityscapes' labelIds: 23 sky, 7 road, 8 sidewalk, 11 building, 26 car, ...; 34 lane marking).
            "objects": per object of `scene.objects` (O of them), `torchflow.truth.semantics.
                object_metadata`: {"id": (O,) int64, "name": list of str, "class_id": (O,) int64,
                "world_T_object": (O, 2, 4, 4) float64 at `frame` and `frame + step`, "camera_T_box":
                (O, 4, 4), "box_size": (O, 3), "box_corners": (O, 8, 3) float64, the object's bounding
                box in the camera of `frame`}.
        and always "intrinsics" (3, 3) float64 K (of both cameras of a stereo rig) and "world_T_camera"
        (2, 4, 4) float64, the poses of `frame` and `frame + step` (of the left camera; the right one's is
        `scene.camera_pose(frame, "right")`).
    """
    return _pair(_frame_cache(scene, outputs, PairOptions.of(options, "render_pair"), step), frame)


def render_sequence(
    scene: Scene, frames=None, *, step: int = 1, outputs=DEFAULT_OUTPUTS, prefetch: bool = False, **options
) -> Iterator[tuple[int, dict]]:
    """The pairs (frame, frame + step) of a scene, each frame rendered once.

    Args:
        scene: the scene.
        frames: first frames of the pairs, each in [0, num_frames - 1 - step] (default every pair, in
            order).
        step: as `render_pair`: each pair is (frame, frame + step).
        outputs, options: as `render_pair` (the `torchflow.truth.request.PairOptions` fields).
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
    cache = _frame_cache(scene, outputs, PairOptions.of(options, "render_sequence"), step, shared=True)
    frames = range(scene.num_frames - cache.step) if frames is None else frames
    if not prefetch:
        for frame in frames:
            yield frame, _pair(cache, frame)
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
            yield frame, _pair(cache, frame)
    finally:
        cache.cancel()
        # a collection in the image thread itself may finalise this generator: it cannot wait for itself
        pool.shutdown(wait=not threading.current_thread().name.startswith(_PREFETCH_THREAD))


def _frame_cache(scene: Scene, outputs, options: PairOptions, step, shared: bool = False) -> FrameCache:
    """The frame cache of a request, after checking its step and outputs."""
    step = check_pair_step(scene, step)
    outputs = check_outputs(outputs, scene.baseline, scene=scene.name)
    return FrameCache(scene, outputs, options, step, shared=shared)


def _pair(cache: FrameCache, frame: int) -> dict:
    """The requested outputs of the pair (frame, frame + step), read from and made by `cache`."""
    scene, outputs, step = cache.scene, cache.outputs, cache.step
    check_pair_frame(scene, frame, step)
    last = frame + step
    views = (cache.view(frame), cache.view(last))
    result = {
        "intrinsics": scene.intrinsics.K,
        "world_T_camera": torch.stack([view.world_T_camera for view in views]),
    }
    tolerance = cache.options.occlusion_tolerance
    result.update(_flows(views, outputs, scene.moving_objects, tolerance))
    kept = _first_frame(views[0], outputs)
    if "depth_next" in outputs:
        kept["depth_next"] = views[1].fragments().depth[0]
    result.update({key: value.clone() for key, value in kept.items()} if cache.shared else kept)
    result.update(_computed(views[0], outputs))
    if outputs & {"disparity_mask", "disparity_valid"}:
        mask = stereo.right_mask(views[0], cache.view(frame, camera="right"), tolerance)
        values = {"disparity_mask": mask, "disparity_valid": mask == 0}
        result.update({key: values[key] for key in outputs & set(values)})
    if "objects" in outputs:
        result["objects"] = object_metadata(scene, frame, views[0].camera_T_objects, step)
    for key, (k, camera, linear) in IMAGE_SOURCES.items():
        if key in outputs:
            image = cache.image(frame + k * step, camera, linear=linear)
            result[key] = image.clone() if cache.shared else image
    return result


def _flows(views, outputs: set, moving: bool, tolerance: float) -> dict:
    """The requested flows, masks, valid maps, scene flows and moved disparities of both directions."""
    result = {}
    for flow_key, mask_key, valid_key, scene_key, disparity_key, all_key, src, dst in _DIRECTIONS:
        wanted = outputs & {flow_key, mask_key, valid_key, scene_key, disparity_key, all_key}
        if not wanted:
            continue
        source, target = views[src], views[dst]
        motion = object_motions(source.camera_T_objects, target.camera_T_objects, moving)
        # the destination is rasterised only for the occlusion test of a mask
        masked = wanted & {mask_key, valid_key, scene_key}
        occlusion = (target.fragments(), target.verts, target.faces) if masked else (None,) * 3
        fragments = source.fragments()
        deforming = tuple(k for k, obj in enumerate(source.scene.objects) if obj.deformation is not None)
        flow, mask, moved, *unmasked = point_flow(
            fragments,
            motion,
            source.intrinsics,
            source.near,
            *occlusion,
            tolerance,
            moved=True,
            face_solid=target.face_solid,
            face_slot=source.face_slot,
            unmasked=all_key in wanted,
            vertex_motion=(source.verts, target.verts, source.faces) if deforming else None,
            deforming=deforming,
        )
        values = {flow_key: flow, mask_key: mask, valid_key: None if mask is None else mask == 0}
        if unmasked:
            values[all_key] = unmasked[0]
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
    """Points, disparity, the class map and the non-rigid map of the first frame, where asked for (new
    tensors each)."""
    result = {}
    if "points" in outputs:
        result["points"] = stereo.camera_points(view.fragments(), view.intrinsics)
    if "disparity" in outputs:
        result["disparity"] = stereo.disparity(
            view.fragments().depth[0], view.intrinsics.fx, view.scene.baseline
        )
    if "class_id" in outputs:
        result["class_id"] = class_map(view)
    if "nonrigid" in outputs:
        result["nonrigid"] = nonrigid_map(view)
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
        result["object_id"] = fragments.object_id[0]
    return result
