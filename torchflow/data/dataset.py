"""A map-style torch Dataset of rendered frame pairs (or clips) with exact ground truth.

`SyntheticDrivingDataset` serves, by its preset:

- "paper" (the default): every consecutive pair of the paper's 32 sequences
  (`torchflow.scene.presets.PAPER_SEQUENCES`), sequences in the order given (by default PAPER_SEQUENCES
  order), pairs in frame order within each, so index 0 is (S1T1, frame 0) and the last index is
  (complex-S4T4, frame 8). The full preset has `PAPER_LENGTH` = 460 pairs: 4 textures × (39 + 19 + 12 + 9)
  = 316 plain and 16 × 9 = 144 complex.
- "scenes" (implied by `scenes=[...]`): every pair of each given scene file or `Scene`, in the order
  given, as "paper" does for its sequences.
- "random": each pair's speed, road texture, 0-2 moving vehicles, camera yaw/pitch amplitude, buildings
  and start along the road drawn from `RandomRanges` (`torchflow.scene.random_scenes`), with a generator
  seeded by (seed, index) alone.

`clip=N` serves clips of N frames instead of pairs (each frame rendered once,
`torchflow.truth.render_sequence`; every pair of a clip is bit-identical to the pair sample), and with
`tracks=K` the exact tracks of K points through the clip (`torchflow.truth.render_tracks`); `step=k`
pairs frame t with frame t + k (`torchflow.truth.render_pair`'s step). `baseline=` (metres) gives every
scene a stereo rig; `factors={"fog": 0.02, ...}` sets fixed image-formation factor strengths
(`torchflow.scene.presets.FACTOR_STRENGTHS`) on every scene, which change the images only, never the
ground truth. `augment=torchflow.data.augment.Augment(...)` adds the exact training augmentations, drawn
from a generator seeded by (augment seed, dataset seed, index) alone.

Sample keys are render_pair's names (`torchflow.data.samples`); invalid flow is 0, not NaN: `flow` is
finite everywhere and `valid` says where it is the ground truth, which a loss multiplied by `valid` needs.

A size whose working memory cannot fit is refused when the dataset is made, with one line saying how much
it needs (`torchflow.data.samples.sample_bytes_per_pixel`; `memory_limit=` overrides the memory available).

Scenes are built lazily, on first use in each process, and cached per process; the dataset object holds
only names, paths and settings (and the Scenes given as objects), so pickling it for DataLoader workers
is cheap. Rendering uses torch's intra-op threads; with DataLoader workers on a small machine give each
worker one thread, or the workers oversubscribe the cores and render 10-50× slower:

    loader = DataLoader(dataset, batch_size=4, num_workers=2, worker_init_fn=worker_init)
"""

from __future__ import annotations

import bisect

import torch

from torchflow.arguments import (
    DEFAULT_SUPERSAMPLE,
    PAPER_SIZE,
    check_device,
    check_memory_limit,
    check_seed,
    check_size,
    check_step,
    check_supersample,
    is_int,
)
from torchflow.data.augment import AUGMENTED_KEYS, Augment, AugmentParams, augment_generator
from torchflow.data.samples import (
    DEFAULT_SAMPLE_OUTPUTS,
    check_outputs,
    clip_tracks,
    render_clip,
    render_sample,
    sample_bytes_per_pixel,
    tracks_seed,
)
from torchflow.data.sources import (
    check_baseline,
    check_factors,
    check_preset,
    check_scenes,
    check_sequences,
    check_tracks,
    listed,
    paper_frames,
)
from torchflow.errors import UserError
from torchflow.render.image import DEFAULT_SUPERSAMPLE_MODE, SUPERSAMPLE_MODES
from torchflow.scene import presets
from torchflow.scene.loading.scene_files import load_scene
from torchflow.scene.random_scenes import RandomRanges, random_pair
from torchflow.scene.scene import Scene
from torchflow.truth.outputs import CLIP_KEYS, stereo_outputs

__all__ = ["PAPER_LENGTH", "SyntheticDrivingDataset", "worker_init"]

PAPER_LENGTH = 460
"""Pairs of the full paper preset."""


def worker_init(worker_id: int) -> None:
    """`worker_init_fn` for DataLoader workers: one torch thread per worker (no oversubscription)."""
    torch.set_num_threads(1)


class SyntheticDrivingDataset(torch.utils.data.Dataset):
    """Frame pairs of urban driving scenes, rendered on demand with exact ground truth.

    Args:
        preset: "paper" (the default), every consecutive pair of the 32 sequences of
            `torchflow.scene.presets` (module docstring); "random", `length` pairs of scenes drawn from
            `ranges`: pair i depends only on (seed, i), whatever the length, order of access or process;
            or "scenes", every pair of each of `scenes`, which giving `scenes` implies (leave `preset` at
            its default; "random" with `scenes` is an error).
        sequences: "paper" only: names from PAPER_SEQUENCES to use, in this order (default all, in
            PAPER_SEQUENCES order); a single name may be given as a string.
        outputs: sample entries to compute (see Returns), render_pair's names; the old "depth1",
            "object_id1" and "poses" are accepted until the next release (a DeprecationWarning) for
            "depth", "object_id" and "world_T_camera".
        size: (H, W) of the images. "paper" and "random" build the paper's 640×480 camera at it (None:
            `PAPER_SIZE`, 480×640); "scenes" rescales each scene's camera to it (`Intrinsics.scaled`;
            None: each scene's own size, which must then agree for a DataLoader to batch them).
        dtype: float32 or float64 of flow and depth (images are always float32).
        device: where to render (default CPU; keep CPU when DataLoader workers render).
        supersample: image supersampling k in `SUPERSAMPLES` (see `torchflow.render.image`).
        supersample_mode: "adaptive" (default: k × k samples only where a pixel's footprint changes
            surface) or "full" (every pixel at k×).
        length: "random" only: number of pairs.
        seed: "random" only: an int in [0, 2**31).
        ranges: "random" only: a `RandomRanges` (default `RandomRanges()`).
        augment: a `torchflow.data.augment.Augment` of exact training augmentations (zoom and crop through
            the camera, horizontal flip, photometric jitter of the images), or None for none (the
            default). Its draws for index i depend only on (augment.seed, seed, i); the samples are then
            augment.crop in size (`size` stays the size of the scene camera that is zoomed and cropped).
        clip: None for pairs (the default), or N >= 2: each sample is a clip of N frames (see Clips);
            "paper" and "scenes" then index every clip that fits, by scene and then first frame (a scene
            of F frames gives F − N + 1; N may not exceed any chosen scene's F), and "random" gives
            `length` clips, clip i of scene i (its first pair is pair sample i).
        baseline: None (each scene's own camera: mono for "paper" and "random") or the stereo baseline
            in metres of every scene's rig; for "random", `ranges.baseline` may draw it per sample instead.
        step: k >= 1: each pair is frames (t, t + k) (default 1, consecutive frames), its flow and every
            other entry from one to the other directly; a clip holds frames t + j · k. For "paper" and
            "scenes" a sample must fit in every chosen scene.
        scenes: "scenes": scene files (paths, loaded with `torchflow.scene.load_scene`) or `Scene`s, or a
            single one. Paths are kept as paths and loaded in each process, Scenes pickled as they are.
        factors: None, or fixed factor strengths set on every scene ({"fog": 0.02, "blur": 0.5}: names and
            ranges of `torchflow.scene.presets.FACTOR_STRENGTHS`); for "random" they replace what
            `ranges` draws for those factors. They change the images only: the ground truth is the same
            to the bit.
        memory_limit: bytes a sample may use while it is rendered (default: the memory available when
            the dataset is made); a size that needs more is refused at once.
        tracks: None (the default), or K >= 1 with `clip`: each clip also holds the tracks of K points
            (see Clips; `torchflow.data.samples.clip_tracks`, seeded by (seed, index) alone).

    Returns (per index, a dict with the requested entries and always "meta"):
        "image1", "image2": (3, H, W) float32 RGB in [0, 1] of frames t and t + step.
        "flow", "flow_backward": (2, H, W) dtype, u right / v down in pixels, t -> t + step (backward:
            t + step -> t); 0 where "valid" ("valid_backward") is False, never NaN.
        "valid", "valid_backward": (H, W) bool, where the flow is the ground truth (visible at both).
        "mask", "mask_backward": (H, W) uint8 codes of `torchflow.truth.flow` (0 valid, 1 sky, 2 leaves,
            3 occluded, 4 behind).
        "depth": (H, W) dtype camera z at t, +inf on sky; "object_id", "face_id": (H, W) int64, -1 on sky.
        "intrinsics": (3, 3) float64 K of the rescaled (and zoomed and cropped) camera;
            "world_T_camera": (2, 4, 4) float64 of frames t and t + step (of the mirrored world when
            flipped).
        every other output of `torchflow.truth.outputs.TABLE` ("depth_next", "points", "scene_flow",
            "scene_flow_backward", "class_id", "objects", the linear images, the disparities and the right
            images): as render_pair gives them, except that "scene_flow" and "scene_flow_backward" are 0
            where "valid" ("valid_backward") is False and "points", "disparity" and "disparity_next" 0
            where render_pair's are NaN. The disparities and the right images need a stereo rig;
            "objects" is not available for clips; with augment only `AUGMENTED_KEYS` are served.
        "meta": {"sequence": str, "frame": int (t), "speed": int (1-4), "texture": int (1-4),
            "complex": bool}; for "random": sequence "random-{seed}-{i}", speed a float in units of
            S1 (1.8 m/s), complex whether any vehicle moves, frame the perturbation phase in frames; for
            "scenes": {"sequence": the scene's name, "scene": its position in `scenes`, "frame": t}; with
            `augment`, also "augment": {"zoom": float, "crop_x": int, "crop_y": int, "flip": bool};
            with a stereo rig, also "baseline": float, metres; with a step k > 1, also "step": k; with
            factors (given or drawn), also "factors": {name: strength}.

    Clips (`clip=N`; the same dict, pair entries stacked along a new first dimension, pair j being
    frames t + j k and t + (j + 1) k for the step k; "image1", "image2" or "images" in `outputs` asks for
    "images"):
        "images": (N, 3, H, W) float32 RGB in [0, 1] of frames t, t + k, .., t + (N − 1) k.
        "flow", "flow_backward": (N − 1, 2, H, W) dtype; "valid", "valid_backward": (N − 1, H, W) bool;
            "mask": (N − 1, H, W) uint8; "depth", "object_id": (N − 1, H, W), of each pair's first frame.
        "intrinsics": (3, 3) float64, one camera for the clip; "world_T_camera": (N, 4, 4) float64 of
            each frame.
        "meta": as for pairs, frame being t, the clip's first frame. With `augment`, every frame and
            flow of a clip has the same zoom, crop and flip, and the photometric jitter is drawn once
            per clip (each frame its own colour transform with `colour_per_frame`, its own noise).
        with `tracks=K`: "tracks" (K, N, 2) float32 (x, y) pixels of each point at each frame (0 where
            none: behind the camera), "visible" (K, N) bool (in front, inside, not hidden: the flow mask's
            exact test), "queries" (K, 3) float32 rows (frame index in the clip, x, y). `augment` moves the
            same points as the images (`augment.crop_tracks`): one outside the crop is not visible.

    Example:
        >>> dataset = SyntheticDrivingDataset(size=(48, 64), supersample=1)
        >>> len(dataset), dataset[0]["flow"].shape
        (460, torch.Size([2, 48, 64]))
        >>> foggy = SyntheticDrivingDataset(scenes=["scenes/urban.toml"], factors={"fog": 0.02})
    """

    def __init__(
        self,
        preset: str = "paper",
        sequences=None,
        outputs=DEFAULT_SAMPLE_OUTPUTS,
        size: tuple[int, int] | None = None,
        dtype: torch.dtype = torch.float32,
        device=None,
        supersample: int = DEFAULT_SUPERSAMPLE,
        *,
        length: int | None = None,
        seed: int = 0,
        ranges: RandomRanges | None = None,
        augment: Augment | None = None,
        clip: int | None = None,
        baseline: float | None = None,
        supersample_mode: str = DEFAULT_SUPERSAMPLE_MODE,
        step: int = 1,
        scenes=None,
        factors: dict[str, float] | None = None,
        memory_limit: int | None = None,
        tracks: int | None = None,
    ):
        self.preset = check_preset(preset, scenes, sequences, length, seed, ranges)
        self.sequences = check_sequences(sequences) if self.preset == "paper" else None
        self.scenes = check_scenes(scenes) if self.preset == "scenes" else None
        if self.preset == "random":
            if not is_int(length) or length < 1:
                raise UserError(f"preset='random' needs length, a positive int, got {length!r}")
            ranges = RandomRanges() if ranges is None else ranges
            if not isinstance(ranges, RandomRanges):
                raise UserError(f"ranges must be a RandomRanges, got {type(ranges).__name__}")
        self.length, self.seed, self.ranges = length, check_seed(seed), ranges
        self.size = None if size is None else check_size(size)
        if dtype not in (torch.float32, torch.float64):
            raise UserError(f"dtype must be torch.float32 or torch.float64, got {dtype}")
        self.dtype = dtype
        self.device = None if device is None else str(check_device(device))
        self.supersample = check_supersample(supersample)
        if supersample_mode not in SUPERSAMPLE_MODES:
            raise UserError(f"supersample_mode must be one of {SUPERSAMPLE_MODES}, got {supersample_mode!r}")
        self.supersample_mode = supersample_mode
        self.baseline = check_baseline(baseline, ranges)
        self.factors = check_factors(factors)
        if augment is not None and not isinstance(augment, Augment):
            raise UserError(f"augment must be a torchflow.data.augment.Augment or None, got {augment!r}")
        self.augment = augment
        if clip is not None and (not is_int(clip) or clip < 2):
            raise UserError(f"clip must be None (pairs) or an int >= 2, the frames of a sample, got {clip!r}")
        self.clip = clip
        self.tracks = check_tracks(tracks, clip)
        self.outputs = check_outputs(outputs, clip=clip is not None)
        self._scenes: dict = {}  # built scenes of this process, by sequence name or position in `scenes`
        frames = self._scene_frames()
        self._check_frames(frames, step)
        self.step = step
        self._check_outputs_fit()
        self._check_memory(memory_limit)
        # starts[k]: index of scene k's first pair or clip ("paper", "scenes").
        self._starts = [0]
        for count in frames.values():
            self._starts.append(self._starts[-1] + count - self._span() + 1)
        if self.factors and self.preset != "scenes":
            self.pair_scene(0)  # sets the factors on a first scene: a strength out of range says so now

    # --- construction checks -------------------------------------------------------------------------
    def _scene_frames(self) -> dict:
        """{label: frames} of every scene a "paper" or "scenes" dataset serves ({} for "random"); loads
        the scene files (and so checks them and the factors on them)."""
        if self.preset == "paper":
            return {name: paper_frames(name) for name in self.sequences}
        if self.preset == "scenes":
            return {
                f"scenes[{k}] {self.scene(k).name!r}": self.scene(k).num_frames
                for k in range(len(self.scenes))
            }
        return {}

    def _check_frames(self, frames: dict, step) -> None:
        """`clip` and `step` checked against the scenes' frames: a sample fits in every scene."""
        span = self._frames()
        short = [label for label, count in frames.items() if count < span]
        if self.clip is not None and short:
            shortest = min(frames[label] for label in short)
            kind = "sequences" if self.preset == "paper" else "scenes"
            raise UserError(
                f"clip {self.clip} is longer than {listed(self.preset, short)} (the shortest has {shortest} "
                f"frames); choose clip <= {shortest} or {kind} of at least {self.clip} frames"
            )
        shortest = min(frames, key=frames.get) if frames else None
        where = f"of {listed(self.preset, [shortest])}" if frames else ""
        check_step(step, frames=frames.get(shortest), span=span, where=where)

    def _check_outputs_fit(self) -> None:
        """The outputs checked against the camera, the clip and the augmentation."""
        stereo = stereo_outputs(self.outputs)
        rig = self.baseline is not None or (self.ranges is not None and self.ranges.baseline is not None)
        if self.preset == "scenes" and not rig:
            rig = all(self.scene(k).baseline is not None for k in range(len(self.scenes)))
        if stereo and not rig:
            scenes = ", or scenes with a stereo camera" if self.preset == "scenes" else ""
            raise UserError(
                f"outputs {stereo} need a stereo camera: give baseline (metres), ranges.baseline{scenes}"
            )
        if self.augment is not None:
            refused = [name for name in self.outputs if CLIP_KEYS.get(name, name) not in AUGMENTED_KEYS]
            if refused:
                raise UserError(f"outputs {refused} are not augmented: give augment=None")
        if self.clip is not None and "objects" in self.outputs:
            raise UserError("outputs 'objects' is given for pairs only, not with clip")

    def _check_memory(self, memory_limit) -> None:
        """Every rendered size checked against the memory a sample may use (`check_size`'s ceiling)."""
        memory_limit = check_memory_limit(memory_limit)
        per_pixel = sample_bytes_per_pixel(self.supersample, self.supersample_mode)
        if self.preset == "scenes":
            own = self.size is None
            sizes = {
                (f"the camera size of scenes[{k}]" if own else "size"): self.scene(k).intrinsics.size
                for k in range(len(self.scenes))
            }
        else:
            sizes = {"size": self._size()}
        for name, size in sizes.items():
            rendered = size if self.augment is None else self.augment.output_size(size)
            what = name if rendered == size else f"the crop of Augment (for {name} {size[0]}x{size[1]})"
            check_size(rendered, what, bytes_per_pixel=per_pixel, memory_limit=memory_limit)

    # --- indexing ------------------------------------------------------------------------------------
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

    def locate(self, index: int) -> tuple[str | int, int]:
        """(sequence name for "paper", or position in `scenes` for "scenes"; first frame of the pair or
        clip) of an index."""
        if self.preset == "random":
            raise UserError("locate applies only to preset='paper' and 'scenes'; use pair_scene")
        index = self._check_index(index)
        k = bisect.bisect_right(self._starts, index) - 1
        return (self.sequences[k] if self.preset == "paper" else k), index - self._starts[k]

    def scene(self, key: str | int) -> Scene:
        """The scene of a paper sequence (by name) or of `scenes` (by position) as the dataset renders it
        (its size, baseline and factors), built on first use in this process."""
        if key not in self._scenes:
            if self.preset == "paper":
                height, width = self._size()
                scene = presets.paper_sequence(
                    key, size=(height, width), baseline=self.baseline, **(self.factors or {})
                )
            elif self.preset == "scenes":
                source = self.scenes[key]
                scene = source if isinstance(source, Scene) else load_scene(source)
                if self.size is not None and scene.intrinsics.size != self.size:
                    scene = scene.with_intrinsics(scene.intrinsics.scaled(self.size))
                if self.baseline is not None:
                    scene = scene.with_baseline(self.baseline)
                if self.factors:
                    scene = presets.apply_strengths(scene, self.factors)
            else:
                raise UserError("scene applies only to preset='paper' and 'scenes'; use pair_scene")
            self._scenes[key] = scene
        return self._scenes[key]

    def pair_scene(self, index: int) -> tuple[Scene, int, dict]:
        """(scene, first frame, meta) of the pair or clip at an index: what `dataset[index]` renders."""
        if self.preset == "random":
            index, size = self._check_index(index), self._size()
            scene, frame, meta = random_pair(
                self.seed, index, self.ranges, size, frames=self._span(), baseline=self.baseline
            )
            if self.factors:
                scene = presets.apply_strengths(scene, self.factors)
                meta = {**meta, "factors": {**meta.get("factors", {}), **self.factors}}
        else:
            key, frame = self.locate(index)
            scene = self.scene(key)
            if self.preset == "paper":
                meta = {"sequence": key, "frame": frame}
                meta.update({name: scene.meta[name] for name in ("speed", "texture", "complex")})
            else:
                meta = {"sequence": scene.name, "scene": key, "frame": frame}
            if scene.baseline is not None:
                meta["baseline"] = scene.baseline
            if self.factors:
                meta["factors"] = dict(self.factors)
        if self.step != 1:
            meta = {**meta, "step": self.step}
        return scene, frame, meta

    def _size(self) -> tuple[int, int]:
        """(H, W) of the "paper" and "random" cameras."""
        return PAPER_SIZE if self.size is None else self.size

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
        index = self._check_index(index)  # a random scene's camera has the dataset's size: none is built
        size = self._size() if self.preset == "random" else self.pair_scene(index)[0].intrinsics.size
        return self._augment_draw(index, size)[0]

    def _augment_draw(self, index: int, size: tuple[int, int]) -> tuple[AugmentParams, torch.Generator]:
        dataset_seed = self.seed if self.preset == "random" else 0
        generator = augment_generator(self.augment.seed, index, dataset_seed)
        return self.augment.draw(generator, size, self._frames()), generator

    def __getitem__(self, index: int) -> dict:
        """The pair (or, with `clip`, the clip) at an index: one camera, zoom, crop and flip for all of
        its frames."""
        scene, frame, meta = self.pair_scene(index)
        tracked = scene  # the scene camera, before zoom and crop (Augment.apply moves the tracks)
        if self.augment is not None:
            params, generator = self._augment_draw(self._check_index(index), scene.intrinsics.size)
            scene = scene.with_intrinsics(self.augment.camera(scene.intrinsics, params))
            meta = {**meta, "augment": params.meta()}
        options = dict(dtype=self.dtype, device=self.device, supersample=self.supersample, step=self.step,
                       supersample_mode=self.supersample_mode)  # fmt: skip
        if self.clip is None:
            sample = render_sample(scene, frame, self.outputs, meta, **options)
        else:
            sample = render_clip(scene, frame, self.clip, self.outputs, meta, **options)
        if self.tracks is not None:
            frames = range(frame, frame + self._span(), self.step)
            seed = tracks_seed(self._check_index(index), self.seed if self.preset == "random" else 0)
            found = clip_tracks(tracked, frames, self.tracks, seed, self.device)
            sample.update({key: found[key] for key in ("tracks", "visible", "queries")})
        if self.augment is not None:
            sample = self.augment.apply(sample, params, generator)
        return sample

    def __getitems__(self, indices) -> list[dict]:
        """Samples of several indices (torch's DataLoader fetches a batch through this)."""
        return [self[i] for i in indices]

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_scenes"] = {}  # built scenes are rebuilt where they are used, never pickled
        return state
