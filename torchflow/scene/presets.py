"""The paper's sequences (Onkarappa & Sappa, Table 1): four speeds × four road textures, plain and complex.

- Speeds S1-S4: the per-frame displacement of the on-board camera is 1×, 2×, 3× and 4× that of S1, over
  the same distance, giving 40, 20, 13 and 10 frames.
- Textures T1-T4: four road textures of increasing contrast on the same geometry (they only change the
  images, never the flow).
- Complex sequences: 10 frames, two independently moving vehicles (one oncoming in the opposite lane,
  one coming out of the cross road) and a camera yaw and pitch perturbation of ±0.25°.
- Camera: 640×480, 35 mm lens on a 36 mm wide film back (fx = fy ≈ 622.2 px; the paper does not state the
  sensor size), 24 fps, 1.5 m above the right-hand lane, looking down the road.
- Stereo (not in the paper): `baseline=` adds a rectified right camera that many metres to the right of
  the paper's camera (KITTI's rig is 0.54 m, `KITTI_BASELINE`); by default the camera is mono.
"""

from __future__ import annotations

import re

from torchflow.camera import Intrinsics
from torchflow.errors import UserError
from torchflow.scene.materials import Material
from torchflow.scene.scene import CameraRig, Scene, SceneObject
from torchflow.scene.textures import default_textures
from torchflow.scene.trajectory import ConstantVelocity, OnboardCamera
from torchflow.scene.urban import street, vehicle

FPS = 24.0
S1_SPEED = 1.8  # m/s: 0.075 m per frame; gives the paper's 8.3 px maximum displacement at S1
FRAMES = {1: 40, 2: 20, 3: 13, 4: 10}
COMPLEX_FRAMES = 10
PERTURBATION_DEG = 0.25
PERTURBATION_PERIOD_FRAMES = 10
CAMERA_HEIGHT = 1.5
KITTI_BASELINE = 0.54  # m, the KITTI stereo rig's baseline

# The paper's Table 2: NRMSE of the back-warped first pair of four sequences.
PAPER_NRMSE = {"S1T1": 0.0079, "S4T4": 0.0089, "complex-S1T1": 0.0100, "complex-S4T4": 0.0115}

PAPER_SEQUENCES: tuple[str, ...] = tuple(
    [f"S{s}T{t}" for s in range(1, 5) for t in range(1, 5)]
    + [f"complex-S{s}T{t}" for s in range(1, 5) for t in range(1, 5)]
)

_NAME = re.compile(r"^(complex-)?S([1-4])T([1-4])$")


def paper_intrinsics(*, width: int = 640, height: int = 480) -> Intrinsics:
    """The paper's camera: 35 mm focal length on a 36 mm film back, at the given image size."""
    return Intrinsics.from_focal_length(35.0, 36.0, width=width, height=height)


def paper_sequence(
    name: str, *, width: int = 640, height: int = 480, seed: int = 0, baseline: float | None = None
) -> Scene:
    """The scene of one of the paper's sequences, e.g. "S1T1" or "complex-S4T4" (see PAPER_SEQUENCES).

    Args:
        name: the sequence.
        width, height: the image size (the paper's lens and film back at that size).
        seed: draws the buildings.
        baseline: None for the paper's mono camera, else a stereo rig of this baseline in metres (> 0).
    """
    match = _NAME.match(name) if isinstance(name, str) else None
    if match is None:
        raise UserError(
            f"unknown paper sequence {name!r}; expected one of S1T1..S4T4 or complex-S1T1..complex-S4T4"
        )
    complex_, speed, texture = bool(match.group(1)), int(match.group(2)), int(match.group(3))
    camera = OnboardCamera(
        start=(0.0, -1.75, CAMERA_HEIGHT),
        speed=S1_SPEED * speed,
        yaw_amplitude_deg=PERTURBATION_DEG if complex_ else 0.0,
        pitch_amplitude_deg=PERTURBATION_DEG if complex_ else 0.0,
        period_s=PERTURBATION_PERIOD_FRAMES / FPS,
    )
    objects = [SceneObject("street", street(seed=seed), 0)]
    if complex_:
        car = vehicle()
        other_car = vehicle(paint=Material.PAINT_2)
        objects += [
            SceneObject(
                "oncoming",
                car,
                1,
                ConstantVelocity(start=(22.0, 1.75, 0.0), velocity=(-8.0, 0.0, 0.0), yaw_deg=180.0),
            ),
            SceneObject(
                "crossing",
                other_car,
                2,
                ConstantVelocity(start=(43.0, 8.0, 0.0), velocity=(0.0, -5.0, 0.0), yaw_deg=-90.0),
            ),
        ]
    return Scene(
        objects=tuple(objects),
        camera=CameraRig(paper_intrinsics(width=width, height=height), camera, baseline),
        num_frames=COMPLEX_FRAMES if complex_ else FRAMES[speed],
        fps=FPS,
        name=name,
        meta={"speed": speed, "texture": texture, "complex": complex_, "speed_mps": S1_SPEED * speed},
        textures=default_textures(texture),
    )
