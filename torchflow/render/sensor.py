"""The camera sensor: vignetting, gain and noise on the linear image, then the tone curve.

Model (`torchflow.scene.factors.Sensor`), on the linear image x of a frame (after fog and exposure):

    s = V · x,                       V = 1 − vignetting · (1 − cos⁴ θ)  (θ the ray's angle to the axis)
    y = gain · (s + n),              n ~ N(0, shot · s + read²)          (the linear image, unclamped)
    out = clamp(y, 0, 1) ^ (1 / gamma)

The noise is the Poissonian-Gaussian model of raw sensor data (Foi, Trimeche, Katkovnik & Egiazarian,
"Practical Poissonian-Gaussian noise modeling and fitting for single-image raw-data", IEEE TIP 2008) and
the linear camera model of EMVA Standard 1288: photon shot noise whose variance grows with the signal
(`shot` is the value of one electron at gain 1, so a full well of 1 / shot electrons), a signal-independent
read (dark) noise of standard deviation `read`, both referred to the sensor's input and so amplified by
the gain with the signal: E[y] = gain · s, Var[y] = gain² · (shot · s + read²). The Poisson part is taken
in its Gaussian limit (as Foi et al. do), so the mean is exact at every level. cos⁴ θ is the natural
vignetting of a thin lens; `vignetting` blends it in from 0 (none) to 1 (the full law).

The noise is drawn from its own generator seeded by (Sensor.seed, frame, camera), so a frame's noise is the
same every time it is rendered and differs between frames, cameras and seeds.
"""

from __future__ import annotations

import hashlib

import torch

from torchflow.camera import Intrinsics
from torchflow.scene.factors import Sensor

__all__ = ["noise_seed", "sensor_linear", "tone_curve", "vignetting_map"]


def vignetting_map(intrinsics: Intrinsics, strength: float, dtype=torch.float32, device=None) -> torch.Tensor:
    """(H, W) V = 1 − strength · (1 − cos⁴ θ) of each pixel centre, θ the angle of its ray to the axis."""
    rx, ry = intrinsics.pixel_rays(dtype, device)
    cos2 = (rx[None, :] ** 2 + ry[:, None] ** 2).add_(1).reciprocal_()
    return cos2.mul_(cos2).sub_(1).mul_(strength).add_(1)


def noise_seed(seed: int, frame, camera: str) -> int:
    """A 63-bit generator seed of (seed, frame, camera), stable across runs and machines."""
    digest = hashlib.sha256(f"{seed}/{float(frame)!r}/{camera}".encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1


def sensor_linear(
    image: torch.Tensor, intrinsics: Intrinsics, sensor: Sensor, frame, camera: str = "left"
) -> torch.Tensor:
    """(3, H, W) the sensor's linear output y of a linear image (module docstring), unclamped.

    Args:
        image: (3, H, W) float linear image x (>= 0).
        intrinsics: its camera (for the vignetting).
        sensor: the sensor model.
        frame, camera: which frame and camera the image shows: with `sensor.seed` they seed the noise.

    Returns:
        (3, H, W) in the image's dtype: gain · (V · x + n); `image` itself for an ideal sensor.
    """
    signal = image
    if sensor.vignetting > 0:
        signal = image * vignetting_map(intrinsics, sensor.vignetting, image.dtype, image.device)
    if sensor.shot > 0 or sensor.read > 0:
        generator = torch.Generator(device=image.device).manual_seed(noise_seed(sensor.seed, frame, camera))
        noise = torch.randn(image.shape, generator=generator, dtype=image.dtype, device=image.device)
        sigma = (signal.clamp(min=0) * sensor.shot).add_(sensor.read**2).sqrt_()
        signal = signal + noise.mul_(sigma)
    if sensor.gain != 1:
        signal = signal * sensor.gain
    return signal


def tone_curve(linear: torch.Tensor, gamma: float = 1.0) -> torch.Tensor:
    """(3, H, W) the displayed image: clamp(linear, 0, 1) ^ (1 / gamma) (a new tensor)."""
    out = linear.clamp(0, 1)
    return out if gamma == 1 else out.pow_(1 / gamma)
