"""Recover the camera's ego-motion between two frames of a paper sequence by gradient descent through
rasterisation, interpolation and texture sampling.

Frame t's camera pose is known; frame t + 1 is the target image. Starting from a pose of frame t + 1
whose translation from frame t is 20 % off (in length and direction) and whose yaw and pitch are 0.5°
off, Adam minimises a multi-scale mean squared difference between `torchflow.render.render_image` at
the estimated pose and the target. The gradient reaches the pose through the vertices' camera
coordinates, the rasteriser's differentiable barycentrics, the interpolated texture coordinates and
the bilinear texture samples, and, through `render_image(silhouettes=True)`
(`torchflow.raster.antialias`), the outlines of buildings and road against the sky, which carry most
of the pitch's gradient.

    python3 training_examples/fit_egomotion.py    # S4T4, complex-S4T4, S1T1; frames 0 -> 1; 320×240; out/
    python3 training_examples/fit_egomotion.py --sequences complex-S2T3 --frame 4 --steps 200
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F

from torchflow.render import mip_textures, render_image
from torchflow.scene import presets, transforms
from torchflow.view import FrameView


def pose_from_parameters(position: torch.Tensor, yaw_deg: torch.Tensor, pitch_deg: torch.Tensor):
    """world_T_camera of an on-board camera (the parameterisation of `OnboardCamera`), differentiably:
    rotation Rz(yaw) · Ry(-pitch) · WORLD_R_CAMERA, centre `position` (world, metres)."""
    rotation = transforms.rotation_zyx(yaw_deg, pitch_deg) @ transforms.WORLD_R_CAMERA.to(position.dtype)
    top = torch.cat((rotation, position[:, None]), 1)
    return torch.cat((top, torch.tensor([[0.0, 0.0, 0.0, 1.0]], dtype=position.dtype)), 0)


def parameters_from_pose(pose: torch.Tensor) -> tuple[torch.Tensor, float, float]:
    """(position, yaw°, pitch°) of a roll-free world_T_camera (inverse of `pose_from_parameters`)."""
    vehicle = pose[:3, :3] @ transforms.WORLD_R_CAMERA.T
    yaw = math.degrees(math.atan2(float(vehicle[1, 0]), float(vehicle[0, 0])))
    pitch = math.degrees(math.asin(max(-1.0, min(1.0, float(vehicle[2, 0])))))
    return pose[:3, 3].clone(), yaw, pitch


LEVELS = 4


def pyramid(image: torch.Tensor) -> torch.Tensor:
    """A (3, H, W) image at scales 1, 1/2, ..., 1/2^(LEVELS - 1), flattened and weighted so that the sum
    of squares of a difference is the sum over the scales of its mean squared difference."""
    parts, level = [], image[None]
    for k in range(LEVELS):
        if k:
            level = F.avg_pool2d(level, 2)
        parts.append(level.reshape(-1) / math.sqrt(level.numel()))
    return torch.cat(parts)


def fit(
    sequence: str = "S1T1",
    frame: int = 0,
    steps: int = 150,
    size=(240, 320),
    lr: float = 0.05,
    supersample: int = 2,
    translation_offset: float = 0.2,
    angle_offset_deg: float = 0.5,
    log=None,
) -> dict:
    """Fit frame t + 1's camera pose by Adam on the multi-scale photometric loss, backpropagated through
    the renderer; returns the history of the loss and of the ego-motion errors per iteration.

    `supersample` is the images' k × k supersampling (`render_image`): at k = 1 the aliased texture of
    the distant road makes the loss rough at the sub-millimetre scale, and S1T1 stalls at 2.4 %.
    """
    height, width = size
    scene = presets.paper_sequence(sequence, size=(height, width))
    textures = mip_textures(scene.textures, "cpu")
    origin, _, _ = parameters_from_pose(scene.camera_pose(frame))
    true_position, true_yaw, true_pitch = parameters_from_pose(scene.camera_pose(frame + 1))
    motion = true_position - origin  # the ego-motion's translation
    length = float(motion.norm())
    if length == 0:
        raise ValueError(f"sequence {sequence!r} does not move between frames {frame} and {frame + 1}")
    # Start: the translation 20 % off in length and direction, yaw and pitch 0.5° off.
    sideways = torch.linalg.cross(motion, torch.tensor([0.0, 0.0, 1.0], dtype=motion.dtype))
    sideways = sideways / sideways.norm()
    start = motion * (1 + translation_offset * 0.6) + sideways * length * translation_offset * 0.8
    # Parameters in units of the start's translation length and of the angle offset.
    unit = float(start.norm())
    angles = torch.tensor([true_yaw + angle_offset_deg, true_pitch - angle_offset_deg], dtype=torch.float64)
    params = torch.cat((start / unit, angles / angle_offset_deg))

    def render(pose=None) -> torch.Tensor:
        view = FrameView.of(scene, frame + 1, camera_pose=pose)
        return render_image(view, textures, supersample=supersample, silhouettes=True)

    with torch.no_grad():
        target = pyramid(render())  # frame t + 1 as the scene has it

    def residual(x: torch.Tensor) -> torch.Tensor:
        """The pyramid of rendered minus target image at parameters x."""
        pose = pose_from_parameters(origin + x[:3] * unit, x[3] * angle_offset_deg, x[4] * angle_offset_deg)
        return pyramid(render(pose)) - target

    history = {"loss": [], "translation_error": [], "yaw_error_deg": [], "pitch_error_deg": [], "seconds": []}
    began = time.perf_counter()

    def record(x: torch.Tensor, loss: float) -> None:
        x = x.detach()
        history["translation_error"].append(float((x[:3] * unit - motion).norm()) / length)
        history["yaw_error_deg"].append(abs(float(x[3]) * angle_offset_deg - true_yaw))
        history["pitch_error_deg"].append(abs(float(x[4]) * angle_offset_deg - true_pitch))
        history["loss"].append(loss)
        history["seconds"].append(time.perf_counter() - began)
        step = len(history["loss"]) - 1
        if log is not None and step % 10 == 0:
            log(
                f"step {step:4d}  loss {loss:.3e}  translation error "
                f"{history['translation_error'][-1] * 100:7.4f} %  yaw error "
                f"{history['yaw_error_deg'][-1]:.5f}°  pitch error {history['pitch_error_deg'][-1]:.5f}°"
            )

    params = params.clone().requires_grad_(True)
    # A short second-moment memory (beta2 = 0.9): the weakly observed forward translation's gradient
    # shrinks as the rotation converges, and a long memory would freeze its steps.
    optimiser = torch.optim.Adam([params], lr=lr, betas=(0.9, 0.9))
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, steps, eta_min=lr * 0.01)
    for step in range(steps + 1):
        loss = residual(params).square().sum()
        record(params, float(loss.detach()))
        if step == steps:
            break
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        schedule.step()
    history["translation_m"] = length
    return history


def plot(runs: dict, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(16, 3.6))
    for label, history in runs.items():
        axes[0].semilogy(history["loss"], label=label)
        axes[1].semilogy([e * 100 for e in history["translation_error"]], label=label)
        axes[2].semilogy(history["yaw_error_deg"], label=label)
        axes[3].semilogy(history["pitch_error_deg"], label=label)
    for ax, title_, bar in zip(
        axes,
        ("loss", "translation error (%)", "yaw error (°)", "pitch error (°)"),
        (None, 1.0, 0.02, 0.02),
        strict=True,
    ):
        ax.set_title(title_)
        ax.set_xlabel("iteration")
        ax.grid(True, which="both", alpha=0.3)
        if bar is not None:
            ax.axhline(bar, color="k", lw=0.8, ls="--")
    axes[0].legend()
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    tmp.replace(path)
    plt.close(fig)


def _indent(message: str) -> None:
    print("  " + message, flush=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--sequences", default="S4T4,complex-S4T4,S1T1", help="comma-separated paper sequences"
    )
    parser.add_argument("--frame", type=int, default=0, help="frame t (the target is t + 1)")
    parser.add_argument("--steps", type=int, default=150)
    parser.add_argument("--lr", type=float, default=0.05, help="Adam's learning rate")
    parser.add_argument("--size", default="320x240", metavar="WxH")
    parser.add_argument("--supersample", type=int, default=2, choices=(1, 2, 4))
    parser.add_argument("--plot", default="out/fit_egomotion.png", help="the plot (default: %(default)s)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (the results depend on them)")
    args = parser.parse_args(argv)
    width, height = (int(v) for v in args.size.lower().split("x"))
    torch.set_num_threads(args.threads)
    runs = {}
    for sequence in args.sequences.split(","):
        if sequence not in presets.PAPER_SEQUENCES:
            parser.error(f"unknown sequence {sequence!r}")
        print(f"{sequence}, frames {args.frame} -> {args.frame + 1}, {width}×{height}", flush=True)
        history = fit(
            sequence, args.frame, args.steps, (height, width), args.lr, args.supersample, log=_indent
        )
        print(
            f"  final: translation error {history['translation_error'][-1] * 100:.3f} % of "
            f"{history['translation_m'] * 1000:.1f} mm, yaw error {history['yaw_error_deg'][-1]:.4f}°, "
            f"pitch error {history['pitch_error_deg'][-1]:.4f}°, {history['seconds'][-1]:.1f} s",
            flush=True,
        )
        runs[sequence] = history
    if args.plot:
        title = f"frames {args.frame} -> {args.frame + 1}, {width}×{height}, supersample {args.supersample}"
        plot(runs, Path(args.plot), title)
        print(f"plot: {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
