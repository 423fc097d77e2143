"""Recover a vehicle's position and heading from its image, by gradient descent through the rasteriser.

A car (torchflow's 118-triangle vehicle, flat Lambertian colours per material) stands on a plain
background and is seen by a fixed camera; the target image is rendered at the true pose. From a start
1 m and 10° off, Adam minimises a multi-scale mean squared difference between the rendered and the
target image over (x, y, heading). The image of flat-coloured faces changes with the position only at
the car's outline, so the fit needs the gradient where visibility changes: with
`torchflow.raster.antialias` it converges (to < 2 cm and < 0.2°); without it (``--no-silhouette``)
the position gets no gradient at all and only the heading moves, through the shading.

    python3 training_examples/fit_vehicle_pose.py                 # both runs, plot in out/
    python3 training_examples/fit_vehicle_pose.py --no-silhouette --steps 100
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F

import torchflow as tf
from torchflow.raster import antialias, edge_topology
from torchflow.scene import transforms
from torchflow.scene.materials import Material
from torchflow.scene.urban import vehicle

TRUE_POSE = (0.0, 0.0, 20.0)  # x, y (metres), heading (degrees)
START_OFFSET = (0.8, -0.6, 10.0)  # 1 m and 10° off
BACKGROUND = (0.55, 0.6, 0.55)
COLOURS = {  # flat albedo per material
    int(Material.PAINT): (0.75, 0.12, 0.1),
    int(Material.GLASS): (0.15, 0.2, 0.3),
    int(Material.TYRE): (0.06, 0.06, 0.06),
}
SUN = (-0.4, 0.5, 0.75)


class PoseRenderer:
    """Renders the car at (x, y, heading) as (1, H, W, 3), differentiably in the pose."""

    def __init__(self, size=(120, 160), silhouette: bool = True, dtype=torch.float64):
        height, width = size
        self.intrinsics = tf.Intrinsics.from_focal_length(35.0, 36.0, size=(height, width))
        mesh = vehicle()
        self.verts = mesh.verts.to(dtype)
        self.faces = mesh.faces
        albedo = torch.tensor([COLOURS[int(m)] for m in mesh.face_material], dtype=dtype)
        self.albedo = albedo
        self.background = torch.tensor(BACKGROUND, dtype=dtype)
        # A fixed camera 11 m behind-left of the car, 4.5 m up, looking at it.
        position = torch.tensor([-9.0, -6.0, 4.5], dtype=torch.float64)
        yaw = math.degrees(math.atan2(6.0, 9.0))
        pitch = -math.degrees(math.atan2(4.5 - 0.7, math.hypot(9.0, 6.0)))
        world_T_camera = transforms.rigid(
            transforms.rotation_zyx(yaw, pitch) @ transforms.WORLD_R_CAMERA, position
        )
        self.camera_T_world = transforms.inverse(world_T_camera).to(dtype)
        sun = torch.tensor(SUN, dtype=dtype)
        self.sun = sun / sun.norm()
        self.silhouette = silhouette
        self.topology = edge_topology(self.faces, self.verts)
        self.dtype = dtype

    def __call__(self, pose: torch.Tensor) -> torch.Tensor:
        x, y = pose[0], pose[1]
        rotation = transforms.rotation_zyx(pose[2])  # heading: a yaw about the vertical
        world = self.verts @ rotation.T + torch.stack((x, y, torch.zeros_like(x)))
        r, t = self.camera_T_world[:3, :3], self.camera_T_world[:3, 3]
        cam = world @ r.T + t
        fragments = tf.rasterize(cam, self.faces, self.intrinsics)
        # Flat Lambertian shading from the posed face normals (world frame), then the background.
        p0, p1, p2 = (world[self.faces[:, k]] for k in range(3))
        normal = torch.linalg.cross(p1 - p0, p2 - p0)
        normal = normal / normal.norm(dim=1, keepdim=True)
        light = 0.35 + 0.65 * (normal @ self.sun).clamp(min=0)
        table = torch.cat((self.background[None], self.albedo * light[:, None]))
        color = table[fragments.face_id + 1]
        if self.silhouette:
            color = antialias(color, fragments, cam, self.faces, self.intrinsics, topology=self.topology)
        return color


def pyramid_loss(image: torch.Tensor, target: torch.Tensor, levels: int = 4) -> torch.Tensor:
    """Sum over scales 1, 1/2, 1/4, ... of the mean squared difference (a wider basin than one scale)."""
    a, b = image.permute(0, 3, 1, 2), target.permute(0, 3, 1, 2)
    loss = F.mse_loss(a, b)
    for _ in range(levels - 1):
        a, b = F.avg_pool2d(a, 2), F.avg_pool2d(b, 2)
        loss = loss + F.mse_loss(a, b)
    return loss


def fit(steps: int = 200, size=(120, 160), silhouette: bool = True, lr: float = 0.05, log=None) -> dict:
    """Fit the pose from the 1 m / 10° start; returns the history (loss, position and heading errors)."""
    renderer = PoseRenderer(size, silhouette)
    truth = torch.tensor(TRUE_POSE, dtype=renderer.dtype)
    with torch.no_grad():
        target = renderer(truth)
    # Parameters in units where 1 m and 10° are alike: x, y in metres, heading in tens of degrees.
    scale = torch.tensor([1.0, 1.0, 10.0], dtype=renderer.dtype)
    start = truth + torch.tensor(START_OFFSET, dtype=renderer.dtype)
    params = (start / scale).clone().requires_grad_(True)
    optimiser = torch.optim.Adam([params], lr=lr)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, steps, eta_min=lr * 0.01)
    history = {"loss": [], "position_error_m": [], "heading_error_deg": [], "seconds": []}
    began = time.perf_counter()
    for step in range(steps + 1):
        pose = params * scale
        with torch.no_grad():
            error = pose.detach() - truth
            history["position_error_m"].append(float(error[:2].norm()))
            history["heading_error_deg"].append(float(error[2].abs()))
        loss = pyramid_loss(renderer(pose), target)
        history["loss"].append(float(loss.detach()))
        history["seconds"].append(time.perf_counter() - began)
        if log is not None and (step % 25 == 0 or step == steps):
            log(
                f"step {step:4d}  loss {history['loss'][-1]:.3e}  position error "
                f"{history['position_error_m'][-1] * 100:7.2f} cm  heading error "
                f"{history['heading_error_deg'][-1]:6.3f}°"
            )
        if step == steps:
            break
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        schedule.step()
    history["pose"] = (params * scale).detach().tolist()
    return history


def plot(runs: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for label, history in runs.items():
        axes[0].semilogy(history["loss"], label=label)
        axes[1].semilogy([e * 100 for e in history["position_error_m"]], label=label)
        axes[2].semilogy(history["heading_error_deg"], label=label)
    for ax, title in zip(axes, ("loss", "position error (cm)", "heading error (°)"), strict=True):
        ax.set_title(title)
        ax.set_xlabel("step")
        ax.grid(True, which="both", alpha=0.3)
    axes[1].axhline(2.0, color="k", lw=0.8, ls="--")
    axes[2].axhline(0.2, color="k", lw=0.8, ls="--")
    axes[0].legend()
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
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--size", default="160x120", metavar="WxH")
    parser.add_argument("--lr", type=float, default=0.05)
    parser.add_argument("--no-silhouette", action="store_true", help="only the run without antialias")
    parser.add_argument("--silhouette-only", action="store_true", help="only the run with antialias")
    parser.add_argument("--plot", default="out/fit_vehicle_pose.png", help="the plot (default: %(default)s)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (the results depend on them)")
    args = parser.parse_args(argv)
    width, height = (int(v) for v in args.size.lower().split("x"))
    torch.set_num_threads(args.threads)
    runs = {}
    for silhouette in (True, False):
        if (silhouette and args.no_silhouette) or (not silhouette and args.silhouette_only):
            continue
        label = "with silhouette gradients" if silhouette else "without (antialias off)"
        print(label, flush=True)
        history = fit(
            args.steps, (height, width), silhouette, args.lr, log=lambda m: print("  " + m, flush=True)
        )
        print(
            f"  final: position error {history['position_error_m'][-1] * 100:.3f} cm, heading error "
            f"{history['heading_error_deg'][-1]:.4f}°, {history['seconds'][-1]:.1f} s",
            flush=True,
        )
        runs[label] = history
    if args.plot:
        plot(runs, Path(args.plot))
        print(f"plot: {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
