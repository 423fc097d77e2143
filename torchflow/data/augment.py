"""Augmentation of rendered pairs that keeps the ground truth exact.

Flow training loops augment every pair with a random scale, a random crop to the training size, a
horizontal flip and colour jitter (the recipe of FlowNet, Dosovitskiy et al. 2015, and RAFT, Teed & Deng
2020). Done on a finished image and flow, the scale step resamples the flow, which smears it across
motion boundaries and leaves the valid mask approximate. Here every geometric step is exact:

- Zoom and crop go through the camera. A zoom s scales the focal lengths and a crop at offset (ox, oy)
  of the zoomed image moves the principal point:

      fx' = s·fx,  fy' = s·fy,  cx' = s·cx − ox,  cy' = s·cy − oy,  (width, height) = crop size,

  and the pair is rendered with that camera (`crop_intrinsics`), so image, flow, valid, mask, depth and
  object ids are all exact at the training size; nothing is resampled. The zoomed full image covers
  [0, s·W) × [0, s·H) of the scene camera's W × H; the crop (h, w) lies inside it: the offsets are
  integers drawn uniformly in 0 <= ox <= s·W − w and 0 <= oy <= s·H − h, which needs
  s >= max(h / H, w / W) (checked when the dataset is built). With s = 1 the sample is a pixel-exact
  crop of the full render.
- The horizontal flip (`flip_sample`) mirrors every image-shaped output along x and negates u of the
  flows (a pair's (2, H, W) flow, each of a clip's (N − 1, 2, H, W) flows). Pixel column i becomes
  W − 1 − i, i.e. the centre u becomes W − u, so a point moving from u to u + du moves from W − u to
  W − u − du in the mirror: the flipped flow is exact for the flipped images.
  The flipped sample is the exact view of the mirrored world, and "intrinsics" and "world_T_camera" say so:
  cx' = W − cx, and world'_T_camera' = F_w · world_T_camera · F_c with F_c = diag(−1, 1, 1, 1) (camera x
  mirrored) and F_w = diag(1, −1, 1, 1) (the world mirrored in its y = 0 plane, so the car keeps driving
  along +x). Both poses stay proper rigid transforms, and depth + intrinsics + world_T_camera reproject to
  the flipped flow wherever the world is static.
- Photometric jitter (`jitter_frames`) changes the images only (image1 and image2 of a pair, the
  frames of a clip's "images"), after the render: per-channel gain, brightness, contrast, saturation and
  hue, then a Gaussian defocus, then Gaussian noise, then a clamp to [0, 1]. The defocus is the same on every
  frame, and so is the colour transform (a camera's response does not change between frames) unless
  `colour_per_frame`; the noise is drawn independently per frame.
- A clip of N frames gets one zoom, crop and flip for all its frames and flows, so its frames stay
  consecutive views of one camera.
- Point tracks ("tracks", "visible", "queries" of a clip with tracks) are rendered with the scene camera,
  before zoom and crop, and moved by the same map in closed form (`crop_tracks`): a position (x, y) of the
  scene camera is (s·x − ox, s·y − oy) in the crop, exactly where the zoomed and cropped camera projects
  the point; a point outside the crop is not visible there. The flip maps x to w − x, as it maps pixel
  centres. The tracked points are therefore the same with and without augmentation.

Every draw of a sample comes from one torch.Generator seeded by (Augment.seed, dataset seed, index)
(`augment_generator`), as a fixed-length vector of uniforms followed by the noise, so the augmentation of
sample i is the same whatever the worker, the order of access, the batch size or the process. The vector
has 20 uniforms for a pair; a clip of N frames appends 7 colour uniforms for each frame after the second,
so its first two frames draw what a pair draws and N = 2 is a pair's draw exactly.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass, fields

import torch

from torchflow.arguments import check_seed, check_size
from torchflow.camera import Intrinsics
from torchflow.data.photometric import jitter_frames, jitter_images
from torchflow.errors import UserError

__all__ = [
    "AUGMENTED_KEYS",
    "Augment",
    "AugmentParams",
    "augment_generator",
    "crop_intrinsics",
    "crop_tracks",
    "flip_sample",
]

_DRAWS = 20  # uniforms per pair: zoom, ox, oy, flip, 7 colour numbers per frame, noise, defocus
_COLOUR = 7  # gain r, g, b, brightness, contrast, saturation, hue
# Keys a sample may hold, by how a horizontal flip treats them ("images": a clip's frames).
_MIRRORED = ("image1", "image2", "images", "valid", "valid_backward", "mask", "mask_backward", "depth",
             "object_id", "face_id", "nonrigid")  # fmt: skip
_FLOWS = ("flow", "flow_backward")
_TRACKS = ("tracks", "queries")  # (..., 2) positions (x, y) and (K, 3) rows (frame, x, y): x mirrored
_MIRROR_WORLD = (1.0, -1.0, 1.0, 1.0)  # F_w: world y -> -y
_MIRROR_CAMERA = (-1.0, 1.0, 1.0, 1.0)  # F_c: camera x -> -x
AUGMENTED_KEYS = frozenset({*_MIRRORED, *_FLOWS, *_TRACKS, "visible", "intrinsics", "world_T_camera"})
"""The sample keys an `Augment` keeps exact (flipped, cropped through the camera, the images jittered):
a dataset with `augment` refuses to serve any other."""


@dataclass(frozen=True)
class AugmentParams:
    """The draws of one sample (what `Augment.draw` returns and the dataset's meta["augment"] reports).

    Attributes:
        zoom: focal-length scale s.
        offset: (ox, oy) integer crop offset in the zoomed image, pixels.
        flip: whether the sample is mirrored horizontally.
        gain: per frame (two for a pair, N for a clip of N frames), the (r, g, b) channel gains.
        brightness, contrast, saturation: per frame, the factors (1 leaves the image as it is).
        hue_deg: per frame, the hue rotation in degrees.
        noise_sigma: standard deviation of the Gaussian noise (image units, [0, 1] scale).
        defocus_sigma: standard deviation of the Gaussian defocus, pixels.
        size: (h, w) of the augmented sample.
        colour_per_frame: whether each frame has its own colour transform (`Augment.colour_per_frame`).
    """

    zoom: float
    offset: tuple[int, int]
    flip: bool
    gain: tuple[tuple[float, float, float], ...]
    brightness: tuple[float, ...]
    contrast: tuple[float, ...]
    saturation: tuple[float, ...]
    hue_deg: tuple[float, ...]
    noise_sigma: float
    defocus_sigma: float
    size: tuple[int, int]
    colour_per_frame: bool = False

    def meta(self) -> dict:
        """The geometric draws as a small dict of numbers: zoom, crop_x, crop_y, flip."""
        return {"zoom": self.zoom, "crop_x": self.offset[0], "crop_y": self.offset[1], "flip": self.flip}


@dataclass(frozen=True)
class Augment:
    """Ranges of an exact training augmentation (module docstring); the defaults change nothing.

    Every range is an inclusive (min, max) drawn uniformly per sample, except `zoom`, drawn log-uniformly.

    Attributes:
        crop: (h, w), the output size, two positive ints; None keeps the dataset's size (then a zoom
            above 1 crops the zoomed image back to it).
        zoom: focal-length scale factor s, > 0; needs s >= max(h / H, w / W) for the dataset's (H, W)
            (e.g. (1.0, 2.0) zooms in up to 2×; below 1 zooms out, down to that minimum).
        flip: probability of a horizontal flip, in [0, 1].
        gain: per-channel (r, g, b) multiplier, each channel drawn on its own, >= 0 (colour balance).
        brightness: image multiplier, >= 0 (ColorJitter's brightness 0.4 is (0.6, 1.4)).
        contrast: factor c of x -> m + c · (x − m), m the mean grey of the pair or clip (of the frame
            with `colour_per_frame`), >= 0.
        saturation: factor s of x -> grey + s · (x − grey), grey the BT.601 luma, >= 0 (0: grey image).
        hue_deg: rotation of the colours about the grey axis r = g = b, degrees in [-180, 180]
            (120 maps red to green, green to blue and blue to red).
        noise_sigma: standard deviation of additive Gaussian noise, in image units, >= 0.
        defocus_sigma: standard deviation of a Gaussian defocus blur, pixels, >= 0 (`blur_sigma`, its
            old name, is accepted until the next release with a DeprecationWarning).
        colour_per_frame: draw the colour transform (gain to hue) for each frame on its own instead of
            once for the pair or clip (RAFT's "asymmetric" jitter).
        seed: an int in [0, 2**31); the draws of sample i depend only on (seed, dataset seed, i).

    Example:
        >>> augment = Augment(crop=(240, 320), zoom=(1.0, 1.5), flip=0.5, brightness=(0.6, 1.4))
        >>> params = augment.draw(augment_generator(augment.seed, 7), (360, 480))
        >>> 1.0 <= params.zoom <= 1.5
        True
    """

    crop: tuple[int, int] | None = None
    zoom: tuple[float, float] = (1.0, 1.0)
    flip: float = 0.0
    gain: tuple[float, float] = (1.0, 1.0)
    brightness: tuple[float, float] = (1.0, 1.0)
    contrast: tuple[float, float] = (1.0, 1.0)
    saturation: tuple[float, float] = (1.0, 1.0)
    hue_deg: tuple[float, float] = (0.0, 0.0)
    noise_sigma: tuple[float, float] = (0.0, 0.0)
    defocus_sigma: tuple[float, float] = (0.0, 0.0)
    colour_per_frame: bool = False
    seed: int = 0

    def __post_init__(self):
        if self.crop is not None:
            if not isinstance(self.crop, tuple):  # a list would leave the Augment unhashable
                raise UserError(f"Augment.crop must be None or a tuple (h, w), got {self.crop!r}")
            check_size(self.crop, "Augment.crop")
        if isinstance(self.flip, bool) or not isinstance(self.flip, (int, float)) or not 0 <= self.flip <= 1:
            raise UserError(f"Augment.flip must be a probability in [0, 1], got {self.flip!r}")
        if type(self.colour_per_frame) is not bool:
            raise UserError(f"Augment.colour_per_frame must be a bool, got {self.colour_per_frame!r}")
        check_seed(self.seed, "Augment.seed")
        for f in fields(self):
            if f.name in ("crop", "flip", "colour_per_frame", "seed"):
                continue
            value = getattr(self, f.name)
            low, high = {"hue_deg": (-180.0, 180.0)}.get(f.name, (0.0, math.inf))
            ok = (
                isinstance(value, tuple)
                and len(value) == 2
                and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
                and low <= value[0] <= value[1] <= high
                and not (f.name == "zoom" and value[0] <= 0)
                and all(math.isfinite(v) for v in value)
            )
            if not ok:
                bound = "0 < min" if f.name == "zoom" else f"{low} <= min"
                raise UserError(
                    f"Augment.{f.name} must be a tuple (min, max) of finite numbers with {bound} <= max"
                    f"{'' if high == math.inf else f' <= {high}'}, got {value!r}"
                )

    @property
    def blur_sigma(self) -> tuple[float, float]:
        """Deprecated: the old name of `defocus_sigma` ("blur" is the shutter's motion blur)."""
        warnings.warn(
            "Augment.blur_sigma is deprecated: it is Augment.defocus_sigma", DeprecationWarning, stacklevel=2
        )
        return self.defocus_sigma

    def output_size(self, size: tuple[int, int]) -> tuple[int, int]:
        """(h, w) of the augmented samples of a dataset of size (H, W); raises ValueError when the crop
        cannot lie inside the zoomed image at the smallest zoom."""
        crop = size if self.crop is None else self.crop
        needed = max(crop[0] / size[0], crop[1] / size[1])
        if self.zoom[0] * size[0] < crop[0] - 1e-9 or self.zoom[0] * size[1] < crop[1] - 1e-9:
            raise UserError(
                f"Augment.zoom {self.zoom} puts the crop {crop} outside the zoomed image of size {size}: "
                f"the smallest zoom must be >= max(h / H, w / W) = {needed:.6g}"
            )
        return crop

    def draw(self, generator: torch.Generator, size: tuple[int, int], frames: int = 2) -> AugmentParams:
        """The draws of one sample of `frames` frames (2: a pair; N: a clip) for a scene camera of size
        (H, W), from `generator` (it advances by a fixed number of uniforms for a given number of frames,
        whatever the ranges; module docstring)."""
        if type(frames) is not int or frames < 2:
            raise UserError(f"frames must be an int >= 2, got {frames!r}")
        h, w = self.output_size(size)
        u = torch.rand(_DRAWS + _COLOUR * (frames - 2), generator=generator, dtype=torch.float64).tolist()
        low, high = self.zoom
        zoom = low if low == high else low * (high / low) ** u[0]

        def offset(full: int, crop: int, x: float) -> int:
            span = max(0, math.floor(zoom * full - crop + 1e-9))
            return min(int(x * (span + 1)), span)

        def uniform(bounds, x: float) -> float:
            return bounds[0] + (bounds[1] - bounds[0]) * x

        def colour_draws(k: int) -> list[float]:
            start = 4 + _COLOUR * k if k < 2 else _DRAWS + _COLOUR * (k - 2)  # frames 2.. after the pair's
            return u[start : start + _COLOUR]

        colours = []
        for k in range(frames):
            c = colour_draws(k if self.colour_per_frame else 0)
            colours.append(
                (
                    tuple(uniform(self.gain, x) for x in c[:3]),
                    uniform(self.brightness, c[3]),
                    uniform(self.contrast, c[4]),
                    uniform(self.saturation, c[5]),
                    uniform(self.hue_deg, c[6]),
                )
            )
        gain, brightness, contrast, saturation, hue = zip(*colours, strict=True)
        return AugmentParams(
            zoom=zoom,
            offset=(offset(size[1], w, u[1]), offset(size[0], h, u[2])),
            flip=u[3] < self.flip,
            gain=gain,
            brightness=brightness,
            contrast=contrast,
            saturation=saturation,
            hue_deg=hue,
            noise_sigma=uniform(self.noise_sigma, u[18]),
            defocus_sigma=uniform(self.defocus_sigma, u[19]),
            size=(h, w),
            colour_per_frame=self.colour_per_frame,
        )

    def camera(self, intrinsics: Intrinsics, params: AugmentParams) -> Intrinsics:
        """The scene camera zoomed and cropped as `params` says (`crop_intrinsics`)."""
        size = self.output_size(intrinsics.size)
        return crop_intrinsics(intrinsics, params.zoom, params.offset, size)

    def apply(self, sample: dict, params: AugmentParams, generator: torch.Generator) -> dict:
        """Flip and jitter a sample (a pair or a clip) rendered with `self.camera(...)`, its tracks (rendered
        with the scene camera) moved into the crop first (`crop_tracks`); `generator` draws the noise."""
        if "tracks" in sample:
            moved = crop_tracks(sample["tracks"], sample["visible"], sample["queries"], params.zoom,
                                params.offset, params.size)  # fmt: skip
            sample = {**sample, **dict(zip(("tracks", "visible", "queries"), moved, strict=True))}
        if params.flip:
            sample = flip_sample(sample, params.size[1])
        if "images" in sample:
            sample = dict(sample)
            sample["images"] = torch.stack(jitter_frames(sample["images"], params, generator))
        elif "image1" in sample or "image2" in sample:
            sample = dict(sample)
            images = jitter_images(sample.get("image1"), sample.get("image2"), params, generator)
            for key, image in zip(("image1", "image2"), images, strict=True):
                if image is not None:
                    sample[key] = image
        return sample


def _accepting_blur_sigma(dataclass_init):
    """`Augment.__init__` that also takes `blur_sigma=`, the old name of `defocus_sigma`, until the next
    release (with a DeprecationWarning)."""

    @functools.wraps(dataclass_init)
    def init(self, *args, blur_sigma=None, **kwargs):
        if blur_sigma is not None:
            if "defocus_sigma" in kwargs:
                raise UserError("give Augment.defocus_sigma or its old name blur_sigma, not both")
            warnings.warn(
                "Augment(blur_sigma=...) is deprecated: give defocus_sigma=", DeprecationWarning, stacklevel=2
            )
            kwargs["defocus_sigma"] = blur_sigma
        dataclass_init(self, *args, **kwargs)

    return init


Augment.__init__ = _accepting_blur_sigma(Augment.__init__)


def augment_generator(augment_seed: int, index: int, dataset_seed: int = 0) -> torch.Generator:
    """The torch.Generator of sample `index`'s augmentation: a function of its three arguments alone.

    torch's CPU generator keeps 32 bits of its seed, so the stream is index + base (mod 2**32) with
    base = 0x80000000 + dataset_seed · 0x9E3779B1 + augment_seed · 0x85EBCA77: within one pair of seeds
    every index < 2**32 has its own stream, and the 2**31 offset keeps it away from the random preset's
    scene stream of the same index (index + dataset_seed · 0x9E3779B1).
    """
    base = 0x80000000 + dataset_seed * 0x9E3779B1 + augment_seed * 0x85EBCA77
    return torch.Generator().manual_seed((index + base) % 2**32)


def crop_intrinsics(
    intrinsics: Intrinsics, zoom: float, offset: tuple[float, float], size: tuple[int, int]
) -> Intrinsics:
    """The camera that sees the crop at `offset` of the image zoomed by `zoom` (module docstring).

    Args:
        intrinsics: the full camera.
        zoom: focal-length scale s > 0.
        offset: (ox, oy) of the crop's top-left corner in the zoomed image, pixels (any real numbers;
            the dataset draws integers, so that s = 1 gives a pixel-exact crop).
        size: (h, w) of the crop.

    Returns:
        Intrinsics(s·fx, s·fy, s·cx − ox, s·cy − oy, w, h).

    Example:
        >>> crop_intrinsics(Intrinsics(500.0, 500.0, 160.0, 120.0, 320, 240), 2.0, (100, 50), (240, 320))
        Intrinsics(fx=1000.0, fy=1000.0, cx=220.0, cy=190.0, width=320, height=240)
    """
    if isinstance(zoom, bool) or not isinstance(zoom, (int, float)) or not (0 < zoom < math.inf):
        raise UserError(f"zoom must be a positive finite number, got {zoom!r}")
    if len(offset) != 2 or not all(isinstance(o, (int, float)) and math.isfinite(o) for o in offset):
        raise UserError(f"offset must be (ox, oy), two finite numbers, got {offset!r}")
    size = check_size(size)
    return Intrinsics(
        fx=intrinsics.fx * zoom,
        fy=intrinsics.fy * zoom,
        cx=intrinsics.cx * zoom - offset[0],
        cy=intrinsics.cy * zoom - offset[1],
        width=size[1],
        height=size[0],
    )


def crop_tracks(
    tracks: torch.Tensor,
    visible: torch.Tensor,
    queries: torch.Tensor,
    zoom: float,
    offset: tuple[float, float],
    size: tuple[int, int],
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Point tracks of the scene camera moved into the camera `crop_intrinsics` makes of it (module
    docstring): (x, y) -> (s·x − ox, s·y − oy), visible only inside the crop, 0 <= x < w and 0 <= y < h.

    Args:
        tracks: (K, N, 2) positions (x, y) in the scene camera's pixels (pixel centres at + 0.5).
        visible: (K, N) bool, where each is visible in the scene camera.
        queries: (K, 3) rows (frame, x, y); the frame is kept.
        zoom, offset, size: as `crop_intrinsics`: s, (ox, oy) and (h, w).

    Returns:
        (tracks, visible, queries) of the crop, new tensors of the same shapes and dtypes.
    """
    shift = torch.tensor(offset, dtype=torch.float64, device=tracks.device)

    def move(xy: torch.Tensor) -> torch.Tensor:  # in float64, rounded once to the given dtype
        return (xy.to(torch.float64) * zoom - shift).to(xy.dtype)

    moved = move(tracks)
    x, y = moved.unbind(-1)
    inside = (x >= 0) & (x < size[1]) & (y >= 0) & (y < size[0])
    return moved, visible & inside, torch.cat((queries[:, :1], move(queries[:, 1:])), dim=1)


def flip_sample(sample: dict, width: int) -> dict:
    """A sample mirrored horizontally, exactly (module docstring); returns a new dict.

    Images, valid, valid_backward, mask, mask_backward, depth, object_id and face_id are mirrored along x;
    flow and flow_backward are mirrored and their u negated; the x of tracks and queries becomes
    width − x (visible is kept); intrinsics get cx -> width − cx; world_T_camera becomes
    F_w · world_T_camera · F_c; meta is copied unchanged (`AUGMENTED_KEYS`).

    Args:
        sample: a dict with keys of `SyntheticDrivingDataset`, a pair's ((C, H, W) or (H, W) entries) or
            a clip's (the same with a leading frame or pair dimension: flows (N − 1, 2, H, W)).
        width: the image width W (used for the intrinsics).
    """
    unknown = sorted(set(sample) - AUGMENTED_KEYS - {"meta"})
    if unknown:
        raise UserError(f"sample has keys flip_sample does not know how to mirror: {unknown}")
    out = {}
    for key, value in sample.items():
        if key in _MIRRORED:
            out[key] = value.flip(-1)
        elif key in _FLOWS:
            mirrored = value.flip(-1)
            # + 0.0 turns the -0.0 of negated zeros into 0.0, so invalid pixels stay exactly +0.
            out[key] = torch.cat((-mirrored[..., :1, :, :] + 0.0, mirrored[..., 1:, :, :]), dim=-3)
        elif key in _TRACKS:
            out[key] = value.clone()  # x is the last-but-one column of (x, y) and of (frame, x, y)
            out[key][..., -2] = width - value[..., -2]
        elif key == "visible":
            out[key] = value
        elif key == "intrinsics":
            k = value.clone()
            k[0, 2] = width - k[0, 2]
            out[key] = k
        elif key == "world_T_camera":
            world = torch.tensor(_MIRROR_WORLD, dtype=value.dtype, device=value.device)
            camera = torch.tensor(_MIRROR_CAMERA, dtype=value.dtype, device=value.device)
            out[key] = world[:, None] * value * camera  # diag(F_w) · P · diag(F_c)
        else:
            out[key] = dict(value)
    return out
