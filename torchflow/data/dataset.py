"""A map-style torch Dataset of rendered frame pairs with exact ground truth, and a tiny test pair.

`SyntheticDrivingDataset` serves every consecutive pair of the paper's 32 sequences
(`torchflow.scene.presets.PAPER_SEQUENCES`): sequences in the order given (by default PAPER_SEQUENCES order),
pairs in frame order within each, so index 0 is (S1T1, frame 0) and the last index is
(complex-S4T4, frame 8). The full preset has `PAPER_LENGTH` = 460 pairs: 4 textures × (39 + 19 + 12 + 9)
= 316 plain and 16 × 9 = 144 complex.

`preset="random"` draws each pair's speed, road texture, 0-2 moving vehicles, camera yaw/pitch
amplitude, buildings and start along the road from `RandomRanges` (`torchflow.scene.random_scenes`), with a
generator seeded by (seed, index) alone.

`clip=N` serves clips of N consecutive frames instead of pairs: every clip that fits in each paper
sequence (by sequence, then first frame), or `length` random scenes of N frames; each frame is rendered
once (`torchflow.truth.render_sequence`), and every pair of a clip is bit-identical to the pair sample.

`step=k` pairs frame t with frame t + k instead of t + 1 (`torchflow.truth.render_pair`'s step: each
point moved along its own trajectory, no chaining): "paper" then serves every pair (t, t + k) of each
sequence (F − k of a sequence of F frames), "random" scenes of k + 1 frames, and a clip of N frames holds
frames t, t + k, .., t + (N − 1) k.

`baseline=` (metres) gives every scene a stereo rig, for the disparities and right images among the
stereo and 3D-motion outputs of `torchflow.truth.render_pair`, which samples name as render_pair does.

`augment=torchflow.data.augment.Augment(...)` adds the exact training augmentations (zoom and crop through
the camera, a mirrored flip with u negated, photometric jitter of the images only), drawn from a
generator seeded by (augment seed, dataset seed, index) alone.

Invalid flow is 0, not NaN: `flow` is finite everywhere and `valid` says where it is the ground truth
(`render_pair`'s NaN marks the same pixels), which is what a training loss multiplied by `valid` needs.

Scenes are built lazily, on first use in each process, and cached per process; the dataset object
itself holds only names and settings, so pickling it for DataLoader workers costs a few hundred bytes.
Rendering uses torch's intra-op threads; with DataLoader workers on a small machine give each worker
one thread, or the workers oversubscribe the cores and render 10-50× slower:

    loader = DataLoader(dataset, batch_size=4, num_workers=2, worker_init_fn=worker_init)
"""

from __future__ import annotations

import bisect

import torch

from torchflow.data.augment import Augment, AugmentParams, augment_generator
from torchflow.errors import UserError
from torchflow.render.image import DEFAULT_SUPERSAMPLE_MODE, SUPERSAMPLE_MODES
from torchflow.scene import presets
from torchflow.scene.random_scenes import MOTIONS, RandomRanges, make_pair_scene, random_pair
from torchflow.scene.scene import Scene
from torchflow.truth import MOTION_3D_OUTPUTS, STEREO_OUTPUTS, render_pair, render_sequence

PAPER_LENGTH = 460
DEFAULT_OUTPUTS = ("image1", "image2", "flow", "valid")

# Sample key -> the render_pair output it comes from (None: render_pair returns it always).
_SOURCES = {
    "image1": "image1",
    "image2": "image2",
    "flow": "flow",
    "valid": "valid",
    "mask": "mask",
    "flow_backward": "flow_backward",
    "valid_backward": "valid_backward",
    "depth1": "depth",
    "object_id1": "object_id",
    "intrinsics": None,
    "poses": None,
}
# Stereo and 3D-motion entries keep render_pair's names (torchflow.truth.render_pair documents them).
_STEREO_AND_3D = sorted(
    (MOTION_3D_OUTPUTS | STEREO_OUTPUTS) - {name for name in STEREO_OUTPUTS if name.endswith("_linear")}
)
_SOURCES.update({name: name for name in _STEREO_AND_3D})
# render_pair's names accepted as aliases of the sample keys they fill.
_ALIASES = {"depth": "depth1", "object_id": "object_id1", "world_T_camera": "poses"}
# Flow is zeroed where its validity is False, so the validity is always rendered with it.
_VALIDITY = {
    "flow": "valid",
    "flow_backward": "valid_backward",
    "scene_flow": "valid",
    "scene_flow_backward": "valid_backward",
}
# NaN (no surface, or no point at t + 1) becomes 0, which no true disparity or point is.
_ZEROED = frozenset({"points", "disparity", "disparity_next"})


def worker_init(worker_id: int) -> None:
    """`worker_init_fn` for DataLoader workers: one torch thread per worker (no oversubscription)."""
    torch.set_num_threads(1)


def _check_outputs(outputs) -> tuple[str, ...]:
    if isinstance(outputs, str):
        raise UserError(f"outputs must be a sequence of names, got the string {outputs!r}")
    names = tuple(_ALIASES.get(name, name) for name in outputs)
    unknown = sorted(set(names) - set(_SOURCES))
    if unknown:
        raise UserError(f"outputs has unknown names {unknown}; choose from {sorted(_SOURCES)}")
    return names


def _pair_outputs(names) -> set[str]:
    """The `render_pair` outputs behind sample keys `names`: each key's source, and the validity that
    zeroes a flow where it is not valid."""
    wanted = {_SOURCES[n] for n in names if _SOURCES[n] is not None}
    return wanted | {_VALIDITY[n] for n in names if n in _VALIDITY}


def render_sample(
    scene: Scene,
    frame: int,
    outputs,
    meta: dict,
    *,
    dtype: torch.dtype = torch.float32,
    device=None,
    supersample: int = 2,
    step: int = 1,
    supersample_mode: str = DEFAULT_SUPERSAMPLE_MODE,
) -> dict:
    """One sample dict (keys of `SyntheticDrivingDataset`) of the pair (frame, frame + step) of a scene.

    Only the render_pair outputs behind `outputs` are computed; `meta` is copied into the sample.
    """
    names = _check_outputs(outputs)
    wanted = _pair_outputs(names)
    pair = render_pair(scene, frame, step=step, outputs=tuple(sorted(wanted)), dtype=dtype, device=device,
                       supersample=supersample, supersample_mode=supersample_mode)  # fmt: skip
    sample = {}
    for name in names:
        if name == "intrinsics":
            sample[name] = pair["intrinsics"]
        elif name == "poses":
            sample[name] = pair["world_T_camera"]
        elif name in _VALIDITY or name in _ZEROED:
            # render_pair's flow is NaN exactly where its validity (always rendered with it) is False,
            # so this is masked_fill(~valid, 0) in one cheap pass.
            sample[name] = pair[name].nan_to_num(nan=0.0)
        else:
            sample[name] = pair[_SOURCES[name]]
    sample["meta"] = dict(meta)
    return sample


def render_clip(
    scene: Scene,
    frame: int,
    clip: int,
    outputs,
    meta: dict,
    *,
    dtype: torch.dtype = torch.float32,
    device=None,
    supersample: int = 2,
    step: int = 1,
    supersample_mode: str = DEFAULT_SUPERSAMPLE_MODE,
) -> dict:
    """One clip sample (keys of `SyntheticDrivingDataset(clip=N)`) of the frames frame + j · step,
    j = 0 .. clip − 1.

    The clip's pairs come from `render_sequence`, so each frame is rendered once and pair j of the clip
    is bit-identical to `render_sample(scene, frame + j · step, ..., step=step)`. Any of "image1",
    "image2" gives "images", every frame of the clip; `meta` is copied into the sample.
    """
    names = _check_outputs(outputs)
    wanted = _pair_outputs(names)
    if wanted & {"image1", "image2"}:
        wanted |= {"image1", "image2"}
    frames = range(frame, frame + (clip - 1) * step, step)
    options = dict(outputs=tuple(sorted(wanted)), dtype=dtype, device=device, supersample=supersample,
                   step=step, supersample_mode=supersample_mode)  # fmt: skip
    pairs = [pair for _, pair in render_sequence(scene, frames, **options)]
    sample = {}
    for name in names:
        if name in ("image1", "image2"):
            sample["images"] = torch.stack([pair["image1"] for pair in pairs] + [pairs[-1]["image2"]])
        elif name == "intrinsics":
            sample[name] = pairs[0]["intrinsics"]
        elif name == "poses":
            poses = [pair["world_T_camera"][0] for pair in pairs] + [pairs[-1]["world_T_camera"][1]]
            sample[name] = torch.stack(poses)
        elif name in _VALIDITY or name in _ZEROED:
            sample[name] = torch.stack([pair[name].nan_to_num(nan=0.0) for pair in pairs])
        else:
            sample[name] = torch.stack([pair[_SOURCES[name]] for pair in pairs])
    sample["meta"] = dict(meta)
    return sample


def _clip_outputs(outputs):
    """A clip's outputs in the pair names: "images" stands for "image1" and "image2"."""
    if isinstance(outputs, str):
        return outputs  # refused by _check_outputs
    names = []
    for name in outputs:
        names.extend(("image1", "image2") if name == "images" else (name,))
    return tuple(dict.fromkeys(names))


def _check_clip(clip, sequences) -> int:
    """`clip` checked: an int >= 2 no longer than any of the paper `sequences` (None for random)."""
    if type(clip) is not int or clip < 2:
        raise UserError(f"clip must be None (pairs) or an int >= 2, the frames of a sample, got {clip!r}")
    short = [name for name in sequences or () if _paper_frames(name) < clip]
    if short:
        shortest = min(_paper_frames(name) for name in short)
        raise UserError(
            f"clip {clip} is longer than sequences {short} (the shortest has {shortest} frames); choose "
            f"clip <= {shortest} or sequences of at least {clip} frames"
        )
    return clip


def _check_step(step, frames: int, sequences) -> int:
    """`step` checked: an int >= 1 whose samples of `frames` frames, step apart, fit in every paper
    `sequences` (None for random)."""
    if type(step) is not int or step < 1:
        raise UserError(f"step must be an int >= 1 (pairs of frames t, t + step), got {step!r}")
    span = (frames - 1) * step + 1
    short = [name for name in sequences or () if _paper_frames(name) < span]
    if short:
        shortest = min(_paper_frames(name) for name in short)
        raise UserError(
            f"step {step} passes the last frame of sequences {short} (a sample spans {span} frames, the "
            f"shortest sequence has {shortest}); choose step <= {(shortest - 1) // (frames - 1)}"
        )
    return step


def _check_stereo(outputs, baseline, ranges, augment, clip) -> None:
    """The stereo settings and outputs of a dataset checked (a UserError naming what is wrong)."""
    if baseline is not None and not (
        isinstance(baseline, (int, float)) and not isinstance(baseline, bool) and 0 < baseline < float("inf")
    ):
        raise UserError(f"baseline must be None (mono) or a positive number of metres, got {baseline!r}")
    if baseline is not None and ranges is not None and ranges.baseline is not None:
        raise UserError("give either baseline or ranges.baseline (a range to draw it from), not both")
    stereo = sorted(set(outputs) & STEREO_OUTPUTS)
    if stereo and baseline is None and (ranges is None or ranges.baseline is None):
        raise UserError(f"outputs {stereo} need a stereo camera: give baseline (metres) or ranges.baseline")
    if augment is not None and set(outputs) & set(_STEREO_AND_3D):
        raise UserError(
            f"outputs {sorted(set(outputs) & set(_STEREO_AND_3D))} are not augmented: give augment=None"
        )
    if clip is not None and "objects" in outputs:
        raise UserError("outputs 'objects' is given for pairs only, not with clip")


def _paper_frames(name: str) -> int:
    return presets.COMPLEX_FRAMES if name.startswith("complex-") else presets.FRAMES[int(name[1])]


def _check_sequences(sequences) -> tuple[str, ...]:
    if sequences is None:
        return presets.PAPER_SEQUENCES
    sequences = (sequences,) if isinstance(sequences, str) else tuple(sequences)
    for name in sequences:
        if name not in presets.PAPER_SEQUENCES:
            raise UserError(
                f"unknown sequence {name!r}; choose from torchflow.scene.presets.PAPER_SEQUENCES "
                "(S1T1..S4T4, complex-S1T1..complex-S4T4)"
            )
    if len(set(sequences)) != len(sequences) or not sequences:
        raise UserError(f"sequences must be distinct and at least one, got {list(sequences)}")
    return sequences


class SyntheticDrivingDataset(torch.utils.data.Dataset):
    """Frame pairs of urban driving scenes, rendered on demand with exact ground truth.

    Args:
        preset: "paper", every consecutive pair of the 32 sequences of `torchflow.scene.presets` (module
            docstring), or "random", `length` pairs of scenes drawn from `ranges`: pair i depends only
            on (seed, i), whatever the length, order of access or process.
        sequences: "paper" only: names from PAPER_SEQUENCES to use, in this order (default all, in
            PAPER_SEQUENCES order); a single name may be given as a string.
        outputs: sample entries to compute (see Returns); render_pair's "depth", "object_id" and
            "world_T_camera" are accepted for "depth1", "object_id1" and "poses".
        size: (H, W) of the images; the paper's 640×480 camera is rescaled to it (None: 480×640).
        dtype: float32 or float64 of flow and depth (images are always float32).
        device: where to render (default CPU; keep CPU when DataLoader workers render).
        supersample: image supersampling k in (1, 2, 4) (see `torchflow.render.image`).
        supersample_mode: "adaptive" (default: k × k samples only where a pixel's footprint changes
            surface) or "full" (every pixel at k×).
        length: "random" only: number of pairs.
        seed: "random" only: an int in [0, 2**31).
        ranges: "random" only: a `RandomRanges` (default `RandomRanges()`).
        augment: a `torchflow.data.augment.Augment` of exact training augmentations (zoom and crop through
            the camera, horizontal flip, photometric jitter of the images), or None for none (the
            default). Its draws for index i depend only on (augment.seed, seed, i); the samples are then
            augment.crop in size (`size` stays the size of the scene camera that is zoomed and cropped).
        clip: None for pairs (the default), or N >= 2: each sample is a clip of N consecutive frames
            (see Clips); "paper" then indexes every clip that fits, by sequence and then first frame
            (each sequence of F frames gives F − N + 1; N may not exceed any chosen sequence's F), and
            "random" gives `length` clips, clip i of scene i (its first pair is pair sample i).
        baseline: None (a mono camera, the default) or the stereo baseline in metres of every scene's
            rig; for "random", `ranges.baseline` may draw it per sample instead.
        step: k >= 1: each pair is frames (t, t + k) (default 1, consecutive frames), its flow and every
            other entry from one to the other directly; a clip holds frames t + j · k. For "paper" a
            sample must fit in every chosen sequence.

    Returns (per index, a dict with the requested entries and always "meta"):
        "image1", "image2": (3, H, W) float32 RGB in [0, 1] of frames t and t + step.
        "flow", "flow_backward": (2, H, W) dtype, u right / v down in pixels, t -> t + step (backward:
            t + step -> t); 0 where "valid" ("valid_backward") is False, never NaN.
        "valid", "valid_backward": (H, W) bool, where the flow is the ground truth (visible at both).
        "mask": (H, W) uint8 codes of `torchflow.truth.flow` (0 valid, 1 sky, 2 leaves, 3 occluded, 4 behind).
        "depth1": (H, W) dtype camera z at t, +inf on sky; "object_id1": (H, W) int64, -1 on sky.
        "intrinsics": (3, 3) float64 K of the rescaled (and zoomed and cropped) camera; "poses":
            (2, 4, 4) float64 world_T_camera of frames t and t + step (of the mirrored world when flipped).
        "depth_next", "points", "scene_flow", "scene_flow_backward", "disparity", "disparity_next",
            "disparity_mask", "disparity_valid", "image_right1", "image_right2", "class_id", "objects":
            as `torchflow.truth.render_pair` gives them, except that "scene_flow" and
            "scene_flow_backward" are 0 where "valid" ("valid_backward") is False and "points",
            "disparity" and "disparity_next" 0 where render_pair's are NaN. The disparities and the
            right images need a stereo rig (`baseline`, or `ranges.baseline`); "objects" is not
            available for clips; none of these is augmented (give augment=None).
        "meta": {"sequence": str, "frame": int (t), "speed": int (1-4), "texture": int (1-4),
            "complex": bool}; for "random": sequence "random-{seed}-{i}", speed a float in units of
            S1 (1.8 m/s), complex whether any vehicle moves, frame the perturbation phase in frames;
            with `augment`, also "augment": {"zoom": float, "crop_x": int, "crop_y": int, "flip": bool};
            with a stereo rig, also "baseline": float, metres; with a step k > 1, also "step": k.

    Clips (`clip=N`; the same dict, pair entries stacked along a new first dimension, pair j being
    frames t + j k and t + (j + 1) k for the step k; "image1", "image2" or "images" in `outputs` asks for
    "images"):
        "images": (N, 3, H, W) float32 RGB in [0, 1] of frames t, t + k, .., t + (N − 1) k.
        "flow", "flow_backward": (N − 1, 2, H, W) dtype; "valid", "valid_backward": (N − 1, H, W) bool;
            "mask": (N − 1, H, W) uint8; "depth1", "object_id1": (N − 1, H, W), of each pair's first frame.
        "intrinsics": (3, 3) float64, one camera for the clip; "poses": (N, 4, 4) float64 world_T_camera
            of each frame.
        "meta": as for pairs, frame being t, the clip's first frame. With `augment`, every frame and
            flow of a clip has the same zoom, crop and flip, and the photometric jitter is drawn once
            per clip (each frame its own colour transform with `colour_per_frame`, its own noise).

    Example:
        >>> dataset = SyntheticDrivingDataset(size=(48, 64), supersample=1)
        >>> len(dataset), dataset[0]["flow"].shape
        (460, torch.Size([2, 48, 64]))
    """

    def __init__(
        self,
        preset: str = "paper",
        sequences=None,
        outputs=DEFAULT_OUTPUTS,
        size: tuple[int, int] | None = None,
        dtype: torch.dtype = torch.float32,
        device=None,
        supersample: int = 2,
        *,
        length: int | None = None,
        seed: int = 0,
        ranges: RandomRanges | None = None,
        augment: Augment | None = None,
        clip: int | None = None,
        baseline: float | None = None,
        supersample_mode: str = DEFAULT_SUPERSAMPLE_MODE,
        step: int = 1,
    ):
        if preset not in ("paper", "random"):
            raise UserError(f"preset must be 'paper' or 'random', got {preset!r}")
        if preset == "paper":
            if length is not None or ranges is not None or seed != 0:
                raise UserError("length, seed and ranges apply only to preset='random'")
            sequences = _check_sequences(sequences)
        else:
            if sequences is not None:
                raise UserError("sequences applies only to preset='paper'")
            if type(length) is not int or length < 1:
                raise UserError(f"preset='random' needs length, a positive int, got {length!r}")
            if type(seed) is not int or not 0 <= seed < 2**31:
                raise UserError(f"seed must be an int in [0, 2**31), got {seed!r}")
            ranges = RandomRanges() if ranges is None else ranges
            if not isinstance(ranges, RandomRanges):
                raise UserError(f"ranges must be a RandomRanges, got {type(ranges).__name__}")
        if size is not None:
            if len(size) != 2 or not all(type(s) is int and s > 0 for s in size):
                raise UserError(f"size must be (H, W), two positive ints, or None, got {size!r}")
            size = (int(size[0]), int(size[1]))
        if dtype not in (torch.float32, torch.float64):
            raise UserError(f"dtype must be torch.float32 or torch.float64, got {dtype}")
        if supersample not in (1, 2, 4):
            raise UserError(f"supersample must be 1, 2 or 4, got {supersample!r}")
        if augment is not None:
            if not isinstance(augment, Augment):
                raise UserError(f"augment must be a torchflow.data.augment.Augment or None, got {augment!r}")
            augment.output_size((480, 640) if size is None else size)
        if clip is not None:
            clip = _check_clip(clip, sequences if preset == "paper" else None)
            outputs = _clip_outputs(outputs)
        self.step = _check_step(step, 2 if clip is None else clip, sequences if preset == "paper" else None)
        _check_stereo(_check_outputs(outputs), baseline, ranges, augment, clip)
        self.baseline = None if baseline is None else float(baseline)
        self.clip = clip
        self.augment = augment
        self.preset = preset
        self.sequences = sequences
        self.length = length
        self.seed = seed
        self.ranges = ranges
        self.outputs = _check_outputs(outputs)
        self.size = size
        self.dtype = dtype
        self.device = None if device is None else str(torch.device(device))
        self.supersample = supersample
        if supersample_mode not in SUPERSAMPLE_MODES:
            raise UserError(f"supersample_mode must be one of {SUPERSAMPLE_MODES}, got {supersample_mode!r}")
        self.supersample_mode = supersample_mode
        # starts[k]: index of sequence k's first pair or clip (paper preset).
        self._starts = [0]
        for name in sequences or ():
            self._starts.append(self._starts[-1] + _paper_frames(name) - self._span() + 1)
        self._scenes: dict[str, Scene] = {}

    def __len__(self) -> int:
        return self.length if self.preset == "random" else self._starts[-1]

    def _check_index(self, index) -> int:
        if isinstance(index, torch.Tensor) and index.numel() == 1 and not index.is_floating_point():
            index = int(index)
        if isinstance(index, bool) or not isinstance(index, int):
            raise TypeError(f"index must be an int, got {index!r}")
        if not -len(self) <= index < len(self):
            raise IndexError(f"index {index} out of range for a dataset of {len(self)} samples")
        return index % len(self)

    def locate(self, index: int) -> tuple[str, int]:
        """(sequence name, first frame of the pair or clip) of an index of the paper preset."""
        if self.preset != "paper":
            raise UserError("locate applies only to preset='paper'; use pair_scene")
        index = self._check_index(index)
        k = bisect.bisect_right(self._starts, index) - 1
        return self.sequences[k], index - self._starts[k]

    def scene(self, name: str) -> Scene:
        """The scene of a paper sequence at the dataset's size, built on first use in this process."""
        if name not in self._scenes:
            height, width = self._size()
            self._scenes[name] = presets.paper_sequence(
                name, size=(height, width), baseline=self.baseline
            )
        return self._scenes[name]

    def pair_scene(self, index: int) -> tuple[Scene, int, dict]:
        """(scene, first frame, meta) of the pair or clip at an index: what `dataset[index]` renders."""
        if self.preset == "random":
            index, size = self._check_index(index), self._size()
            scene, frame, meta = random_pair(
                self.seed, index, self.ranges, size, frames=self._span(), baseline=self.baseline
            )
        else:
            name, frame = self.locate(index)
            scene = self.scene(name)
            meta = {"sequence": name, "frame": frame}
            meta.update({key: scene.meta[key] for key in ("speed", "texture", "complex")})
            if scene.baseline is not None:
                meta["baseline"] = scene.baseline
        if self.step != 1:
            meta = {**meta, "step": self.step}
        return scene, frame, meta

    def _size(self) -> tuple[int, int]:
        return (480, 640) if self.size is None else self.size

    def _frames(self) -> int:
        """Frames of a sample: 2 for a pair, N for a clip."""
        return 2 if self.clip is None else self.clip

    def _span(self) -> int:
        """Frames of a scene that a sample spans, first to last: (frames − 1) · step + 1."""
        return (self._frames() - 1) * self.step + 1

    def augment_params(self, index: int) -> AugmentParams | None:
        """The augmentation draws of an index (None without `augment`), without rendering anything."""
        if self.augment is None:
            return None
        return self._augment_draw(self._check_index(index))[0]

    def _augment_draw(self, index: int) -> tuple[AugmentParams, torch.Generator]:
        dataset_seed = self.seed if self.preset == "random" else 0
        generator = augment_generator(self.augment.seed, index, dataset_seed)
        return self.augment.draw(generator, self._size(), self._frames()), generator

    def __getitem__(self, index: int) -> dict:
        """The pair (or, with `clip`, the clip) at an index: one camera, zoom, crop and flip for all of
        its frames."""
        scene, frame, meta = self.pair_scene(index)
        if self.augment is not None:
            params, generator = self._augment_draw(self._check_index(index))
            scene = scene.with_intrinsics(self.augment.camera(scene.intrinsics, params))
            meta = {**meta, "augment": params.meta()}
        options = dict(
            dtype=self.dtype,
            device=self.device,
            supersample=self.supersample,
            step=self.step,
            supersample_mode=self.supersample_mode,
        )
        if self.clip is None:
            sample = render_sample(scene, frame, self.outputs, meta, **options)
        else:
            sample = render_clip(scene, frame, self.clip, self.outputs, meta, **options)
        if self.augment is not None:
            sample = self.augment.apply(sample, params, generator)
        return sample

    def __getitems__(self, indices) -> list[dict]:
        """Samples of several indices (torch's DataLoader fetches a batch through this)."""
        return [self[i] for i in indices]

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_scenes"] = {}  # scenes are rebuilt where they are used, never pickled
        return state


def make_pair(
    size: tuple[int, int] = (64, 64),
    motion: str = "forward",
    seed: int = 0,
    outputs=DEFAULT_OUTPUTS,
    supersample: int = 1,
) -> dict:
    """A tiny exact sample with the keys of `SyntheticDrivingDataset`, for tests (~15 ms at 64×64 on one
    CPU thread after the first call, which builds the default textures).

    The scene is `make_pair_scene(size, motion, seed)` (a ground plane and a box), frames 0 and 1.

    Example:
        def test_flow_is_finite_and_masked():
            sample = make_pair(size=(32, 48), motion="rotation")
            assert sample["flow"].shape == (2, 32, 48) and torch.isfinite(sample["flow"]).all()
            assert (sample["flow"][:, ~sample["valid"]] == 0).all()
    """
    scene = make_pair_scene(size, motion, seed)
    meta = {"sequence": scene.name, "frame": 0, **scene.meta}
    return render_sample(scene, 0, outputs, meta, supersample=supersample)


__all__ = [
    "DEFAULT_OUTPUTS",
    "MOTIONS",
    "PAPER_LENGTH",
    "RandomRanges",
    "SyntheticDrivingDataset",
    "make_pair",
    "make_pair_scene",
    "render_clip",
    "render_sample",
    "worker_init",
]
