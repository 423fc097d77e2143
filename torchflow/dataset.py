"""A map-style torch Dataset of rendered frame pairs with exact ground truth, and a tiny test pair.

`SyntheticDrivingDataset` serves every consecutive pair of the paper's 32 sequences
(`torchflow.presets.PAPER_SEQUENCES`): sequences in the order given (by default PAPER_SEQUENCES order),
pairs in frame order within each, so index 0 is (S1T1, frame 0) and the last index is
(complex-S4T4, frame 8). The full preset has `PAPER_LENGTH` = 460 pairs: 4 textures × (39 + 19 + 12 + 9)
= 316 plain and 16 × 9 = 144 complex.

`preset="random"` draws each pair's speed, road texture, 0-2 moving vehicles, camera yaw/pitch
amplitude, buildings and start along the road from `RandomRanges`, with a generator seeded by
(seed, index) alone.

`augment=torchflow.augment.Augment(...)` adds the exact training augmentations (zoom and crop through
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
import math
from dataclasses import dataclass, fields
from functools import lru_cache

import torch

from torchflow import presets
from torchflow.augment import Augment, AugmentParams, augment_generator
from torchflow.flow import render_pair
from torchflow.scene.materials import Material
from torchflow.scene.primitives import box, grid
from torchflow.scene.scene import CameraRig, Scene, SceneObject
from torchflow.scene.trajectory import ConstantVelocity, OnboardCamera, Static
from torchflow.scene.urban import StreetLayout, street, vehicle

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
# render_pair's names accepted as aliases of the sample keys they fill.
_ALIASES = {"depth": "depth1", "object_id": "object_id1", "world_T_camera": "poses"}
# Flow is zeroed where its validity is False, so the validity is always rendered with it.
_VALIDITY = {"flow": "valid", "flow_backward": "valid_backward"}
MOTIONS = ("forward", "rotation", "static")


def worker_init(worker_id: int) -> None:
    """`worker_init_fn` for DataLoader workers: one torch thread per worker (no oversubscription)."""
    torch.set_num_threads(1)


def _check_outputs(outputs) -> tuple[str, ...]:
    if isinstance(outputs, str):
        raise ValueError(f"outputs must be a sequence of names, got the string {outputs!r}")
    names = tuple(_ALIASES.get(name, name) for name in outputs)
    unknown = sorted(set(names) - set(_SOURCES))
    if unknown:
        raise ValueError(f"outputs has unknown names {unknown}; choose from {sorted(_SOURCES)}")
    return names


def render_sample(
    scene: Scene,
    frame: int,
    outputs,
    meta: dict,
    *,
    dtype: torch.dtype = torch.float32,
    device=None,
    supersample: int = 2,
) -> dict:
    """One sample dict (keys of `SyntheticDrivingDataset`) of the pair (frame, frame + 1) of a scene.

    Only the render_pair outputs behind `outputs` are computed; `meta` is copied into the sample.
    """
    names = _check_outputs(outputs)
    wanted = {_SOURCES[n] for n in names if _SOURCES[n] is not None}
    wanted |= {_VALIDITY[n] for n in names if n in _VALIDITY}
    pair = render_pair(
        scene, frame, outputs=tuple(sorted(wanted)), dtype=dtype, device=device, supersample=supersample
    )
    sample = {}
    for name in names:
        if name == "intrinsics":
            sample[name] = pair["intrinsics"]
        elif name == "poses":
            sample[name] = pair["world_T_camera"]
        elif name in _VALIDITY:
            # render_pair's flow is NaN exactly where its validity (always rendered with it) is False,
            # so this is masked_fill(~valid, 0) in one cheap pass.
            sample[name] = pair[name].nan_to_num(nan=0.0)
        else:
            sample[name] = pair[_SOURCES[name]]
    sample["meta"] = dict(meta)
    return sample


def _paper_frames(name: str) -> int:
    return presets.COMPLEX_FRAMES if name.startswith("complex-") else presets.FRAMES[int(name[1])]


def _check_sequences(sequences) -> tuple[str, ...]:
    if sequences is None:
        return presets.PAPER_SEQUENCES
    sequences = (sequences,) if isinstance(sequences, str) else tuple(sequences)
    for name in sequences:
        if name not in presets.PAPER_SEQUENCES:
            raise ValueError(
                f"unknown sequence {name!r}; choose from torchflow.presets.PAPER_SEQUENCES "
                "(S1T1..S4T4, complex-S1T1..complex-S4T4)"
            )
    if len(set(sequences)) != len(sequences) or not sequences:
        raise ValueError(f"sequences must be distinct and at least one, got {list(sequences)}")
    return sequences


@dataclass(frozen=True)
class RandomRanges:
    """Inclusive (min, max) ranges from which preset="random" draws each pair's scene, uniformly.

    Attributes:
        speed_mps: camera speed in m/s (the paper's S1-S4 are 1.8-7.2).
        texture: road texture level T1-T4, an int.
        vehicles: number of moving vehicles, an int in 0-2 (the oncoming car, then the crossing car).
        yaw_amplitude_deg, pitch_amplitude_deg: camera perturbation amplitudes (the paper's is 0.25).
        building_seed: seed of the buildings along the street, an int >= 0.
        start_x: camera start along the road, metres.
    """

    speed_mps: tuple[float, float] = (presets.S1_SPEED, 4 * presets.S1_SPEED)
    texture: tuple[int, int] = (1, 4)
    vehicles: tuple[int, int] = (0, 2)
    yaw_amplitude_deg: tuple[float, float] = (0.0, 2 * presets.PERTURBATION_DEG)
    pitch_amplitude_deg: tuple[float, float] = (0.0, 2 * presets.PERTURBATION_DEG)
    building_seed: tuple[int, int] = (0, 999)
    start_x: tuple[float, float] = (0.0, 20.0)

    def __post_init__(self):
        limits = {"texture": (1, 4), "vehicles": (0, 2), "building_seed": (0, 2**31 - 1)}
        for f in fields(self):
            value = getattr(self, f.name)
            low, high = limits.get(f.name, (-math.inf, math.inf))
            if f.name in ("speed_mps", "yaw_amplitude_deg", "pitch_amplitude_deg"):
                low = 0.0
            integer = f.name in limits
            ok = (
                isinstance(value, tuple)
                and len(value) == 2
                and all((type(v) is int) if integer else isinstance(v, (int, float)) for v in value)
                and low <= value[0] <= value[1] <= high
            )
            if not ok:
                kind = "ints" if integer else "numbers"
                raise ValueError(
                    f"RandomRanges.{f.name} must be a tuple (min, max) of {kind} with "
                    f"{low} <= min <= max <= {high}, got {value!r}"
                )


class SyntheticDrivingDataset(torch.utils.data.Dataset):
    """Frame pairs of urban driving scenes, rendered on demand with exact ground truth.

    Args:
        preset: "paper", every consecutive pair of the 32 sequences of `torchflow.presets` (module
            docstring), or "random", `length` pairs of scenes drawn from `ranges`: pair i depends only
            on (seed, i), whatever the length, order of access or process.
        sequences: "paper" only: names from PAPER_SEQUENCES to use, in this order (default all, in
            PAPER_SEQUENCES order); a single name may be given as a string.
        outputs: sample entries to compute (see Returns); render_pair's "depth", "object_id" and
            "world_T_camera" are accepted for "depth1", "object_id1" and "poses".
        size: (H, W) of the images; the paper's 640×480 camera is rescaled to it (None: 480×640).
        dtype: float32 or float64 of flow and depth (images are always float32).
        device: where to render (default CPU; keep CPU when DataLoader workers render).
        supersample: image supersampling k in (1, 2, 4) (see `torchflow.render`).
        length: "random" only: number of pairs.
        seed: "random" only: an int in [0, 2**31).
        ranges: "random" only: a `RandomRanges` (default `RandomRanges()`).
        augment: a `torchflow.augment.Augment` of exact training augmentations (zoom and crop through
            the camera, horizontal flip, photometric jitter of the images), or None for none (the
            default). Its draws for index i depend only on (augment.seed, seed, i); the samples are then
            augment.crop in size (`size` stays the size of the scene camera that is zoomed and cropped).

    Returns (per index, a dict with the requested entries and always "meta"):
        "image1", "image2": (3, H, W) float32 RGB in [0, 1] of frames t and t + 1.
        "flow", "flow_backward": (2, H, W) dtype, u right / v down in pixels, t -> t + 1 (backward:
            t + 1 -> t); 0 where "valid" ("valid_backward") is False, never NaN.
        "valid", "valid_backward": (H, W) bool, where the flow is the ground truth (visible at both).
        "mask": (H, W) uint8 codes of `torchflow.flow` (0 valid, 1 sky, 2 leaves, 3 occluded, 4 behind).
        "depth1": (H, W) dtype camera z at t, +inf on sky; "object_id1": (H, W) int64, -1 on sky.
        "intrinsics": (3, 3) float64 K of the rescaled (and zoomed and cropped) camera; "poses":
            (2, 4, 4) float64 world_T_camera of frames t and t + 1 (of the mirrored world when flipped).
        "meta": {"sequence": str, "frame": int (t), "speed": int (1-4), "texture": int (1-4),
            "complex": bool}; for "random": sequence "random-{seed}-{i}", speed a float in units of
            S1 (1.8 m/s), complex whether any vehicle moves, frame the perturbation phase in frames;
            with `augment`, also "augment": {"zoom": float, "crop_x": int, "crop_y": int, "flip": bool}.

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
    ):
        if preset not in ("paper", "random"):
            raise ValueError(f"preset must be 'paper' or 'random', got {preset!r}")
        if preset == "paper":
            if length is not None or ranges is not None or seed != 0:
                raise ValueError("length, seed and ranges apply only to preset='random'")
            sequences = _check_sequences(sequences)
        else:
            if sequences is not None:
                raise ValueError("sequences applies only to preset='paper'")
            if type(length) is not int or length < 1:
                raise ValueError(f"preset='random' needs length, a positive int, got {length!r}")
            if type(seed) is not int or not 0 <= seed < 2**31:
                raise ValueError(f"seed must be an int in [0, 2**31), got {seed!r}")
            ranges = RandomRanges() if ranges is None else ranges
            if not isinstance(ranges, RandomRanges):
                raise ValueError(f"ranges must be a RandomRanges, got {type(ranges).__name__}")
        if size is not None:
            if len(size) != 2 or not all(type(s) is int and s > 0 for s in size):
                raise ValueError(f"size must be (H, W), two positive ints, or None, got {size!r}")
            size = (int(size[0]), int(size[1]))
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype must be torch.float32 or torch.float64, got {dtype}")
        if supersample not in (1, 2, 4):
            raise ValueError(f"supersample must be 1, 2 or 4, got {supersample!r}")
        if augment is not None:
            if not isinstance(augment, Augment):
                raise ValueError(f"augment must be a torchflow.augment.Augment or None, got {augment!r}")
            augment.output_size((480, 640) if size is None else size)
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
        # starts[k]: index of sequence k's first pair (paper preset).
        self._starts = [0]
        for name in sequences or ():
            self._starts.append(self._starts[-1] + _paper_frames(name) - 1)
        self._scenes: dict[str, Scene] = {}

    def __len__(self) -> int:
        return self.length if self.preset == "random" else self._starts[-1]

    def _check_index(self, index) -> int:
        if isinstance(index, torch.Tensor) and index.numel() == 1 and not index.is_floating_point():
            index = int(index)
        if isinstance(index, bool) or not isinstance(index, int):
            raise TypeError(f"index must be an int, got {index!r}")
        if not -len(self) <= index < len(self):
            raise IndexError(f"index {index} out of range for a dataset of {len(self)} pairs")
        return index % len(self)

    def locate(self, index: int) -> tuple[str, int]:
        """(sequence name, first frame of the pair) of an index of the paper preset."""
        if self.preset != "paper":
            raise ValueError("locate applies only to preset='paper'; use pair_scene")
        index = self._check_index(index)
        k = bisect.bisect_right(self._starts, index) - 1
        return self.sequences[k], index - self._starts[k]

    def scene(self, name: str) -> Scene:
        """The scene of a paper sequence at the dataset's size, built on first use in this process."""
        if name not in self._scenes:
            height, width = self._size()
            self._scenes[name] = presets.paper_sequence(name, width=width, height=height)
        return self._scenes[name]

    def pair_scene(self, index: int) -> tuple[Scene, int, dict]:
        """(scene, first frame, meta) of the pair at an index: what `dataset[index]` renders."""
        if self.preset == "random":
            return _random_pair(self.seed, self._check_index(index), self.ranges, self._size())
        name, frame = self.locate(index)
        scene = self.scene(name)
        meta = {"sequence": name, "frame": frame}
        meta.update({key: scene.meta[key] for key in ("speed", "texture", "complex")})
        return scene, frame, meta

    def _size(self) -> tuple[int, int]:
        return (480, 640) if self.size is None else self.size

    def augment_params(self, index: int) -> AugmentParams | None:
        """The augmentation draws of an index (None without `augment`), without rendering anything."""
        if self.augment is None:
            return None
        return self._augment_draw(self._check_index(index))[0]

    def _augment_draw(self, index: int) -> tuple[AugmentParams, torch.Generator]:
        dataset_seed = self.seed if self.preset == "random" else 0
        generator = augment_generator(self.augment.seed, index, dataset_seed)
        return self.augment.draw(generator, self._size()), generator

    def __getitem__(self, index: int) -> dict:
        scene, frame, meta = self.pair_scene(index)
        if self.augment is not None:
            params, generator = self._augment_draw(self._check_index(index))
            scene = scene.with_intrinsics(self.augment.camera(scene.intrinsics, params))
            meta = {**meta, "augment": params.meta()}
        sample = render_sample(
            scene,
            frame,
            self.outputs,
            meta,
            dtype=self.dtype,
            device=self.device,
            supersample=self.supersample,
        )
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


@lru_cache(maxsize=32)
def _street(seed: int):
    return street(seed=seed)


@lru_cache(maxsize=2)
def _vehicle(paint: int):
    return vehicle(paint=paint)


def _random_pair(seed: int, index: int, ranges: RandomRanges, size: tuple[int, int]):
    """(scene, frame, meta) of pair `index` of the random preset: a function of (seed, index) alone.

    Every draw comes from one fixed-length vector of uniforms from a torch.Generator seeded by
    (seed, index), so no parameter's draw depends on another's value. torch's CPU generator keeps only
    32 bits of its seed, so the two are folded into index + seed · 0x9E3779B1 (mod 2**32): within one
    seed every index < 2**32 has its own stream; seeds s and s' share streams only at indices offset by
    (s' - s) · 0x9E3779B1 mod 2**32 (for s' = s + 1, ~2.65e9).
    """
    gen = torch.Generator().manual_seed((index + seed * 0x9E3779B1) % 2**32)
    u = torch.rand(12, generator=gen, dtype=torch.float64).tolist()

    def uniform(bounds, x):
        return bounds[0] + (bounds[1] - bounds[0]) * x

    def integer(bounds, x):
        return min(bounds[0] + int(x * (bounds[1] - bounds[0] + 1)), bounds[1])

    speed = uniform(ranges.speed_mps, u[0])
    texture, vehicles = integer(ranges.texture, u[1]), integer(ranges.vehicles, u[2])
    yaw, pitch = uniform(ranges.yaw_amplitude_deg, u[3]), uniform(ranges.pitch_amplitude_deg, u[4])
    buildings, start_x = integer(ranges.building_seed, u[5]), uniform(ranges.start_x, u[6])
    frame = integer((0, presets.PERTURBATION_PERIOD_FRAMES - 1), u[7])  # phase of the perturbation
    lane = StreetLayout().half_road / 2
    objects = [SceneObject("street", _street(buildings), 0)]
    movers = [
        ConstantVelocity(
            start=(start_x + uniform((15.0, 40.0), u[8]), lane, 0.0),
            velocity=(-uniform((3.0, 10.0), u[9]), 0.0, 0.0),
            yaw_deg=180.0,
        ),
        ConstantVelocity(
            start=(StreetLayout().cross_x - 2.0, uniform((5.0, 12.0), u[10]), 0.0),
            velocity=(0.0, -uniform((2.0, 6.0), u[11]), 0.0),
            yaw_deg=-90.0,
        ),
    ]
    for k, (name, paint) in enumerate(
        (("oncoming", Material.PAINT), ("crossing", Material.PAINT_2))[:vehicles]
    ):
        objects.append(SceneObject(name, _vehicle(int(paint)), k + 1, movers[k]))
    camera = OnboardCamera(
        start=(start_x, -lane, presets.CAMERA_HEIGHT),
        speed=speed,
        yaw_amplitude_deg=yaw,
        pitch_amplitude_deg=pitch,
        period_s=presets.PERTURBATION_PERIOD_FRAMES / presets.FPS,
    )
    height, width = size
    meta = {
        "sequence": f"random-{seed}-{index}",
        "frame": frame,
        "speed": speed / presets.S1_SPEED,
        "texture": texture,
        "complex": vehicles > 0,
    }
    scene = Scene(
        objects=tuple(objects),
        camera=CameraRig(presets.paper_intrinsics(width, height), camera),
        num_frames=frame + 2,
        fps=presets.FPS,
        name=meta["sequence"],
        meta={"speed": meta["speed"], "texture": texture, "complex": vehicles > 0, "speed_mps": speed},
    )
    return scene, frame, meta


def make_pair_scene(size: tuple[int, int] = (64, 64), motion: str = "forward", seed: int = 0) -> Scene:
    """The two-frame scene of `make_pair`: a textured ground plane and a box, camera 1.5 m above ground;
    its meta "speed" is 1 for "forward", else 0.

    Args:
        size: (H, W) of the camera (the paper's lens).
        motion: "forward" (0.5 m along the view), "rotation" (camera yaw and pitch of up to 1°, no
            translation) or "static" (nothing moves: the flow is exactly 0).
        seed: places the box (3-6 m ahead, up to 1 m to either side).
    """
    if motion not in MOTIONS:
        raise ValueError(f"motion must be one of {MOTIONS}, got {motion!r}")
    height, width = size
    gen = torch.Generator().manual_seed(seed)
    ahead, side = (torch.rand(2, generator=gen, dtype=torch.float64) * torch.tensor([3.0, 2.0])).tolist()
    ground = grid((-2.0, -20.0, 0.0), (60.0, 0.0, 0.0), (0.0, 40.0, 0.0), 4, 4, Material.ROAD)
    cube = box((3.0 + ahead, side - 1.0, 0.5), (1.0, 1.0, 1.0), Material.FACADE)
    fps = 24.0
    speed = {"forward": 0.5 * fps, "rotation": 0.0, "static": 0.0}[motion]
    amplitude = 1.0 if motion == "rotation" else 0.0
    camera = OnboardCamera(
        start=(0.0, 0.0, 1.5),
        speed=speed,
        yaw_amplitude_deg=amplitude,
        pitch_amplitude_deg=amplitude,
        period_s=8 / fps,
    )
    return Scene(
        objects=(SceneObject("ground", ground, 0, Static()), SceneObject("box", cube, 1, Static())),
        camera=CameraRig(presets.paper_intrinsics(width, height), camera),
        num_frames=2,
        fps=fps,
        name=f"make_pair-{motion}",
        meta={"speed": 1 if motion == "forward" else 0, "texture": 1, "complex": False},
    )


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
    "render_sample",
    "worker_init",
]
