"""Train a compact coarse-to-fine flow network on torchflow's on-the-fly data; register it as a method.

The network (`FlowNet`) follows the recipe of PWC-Net (Sun et al., "PWC-Net: CNNs for Optical Flow Using
Pyramid, Warping, and Cost Volume", CVPR 2018), cut down to ~0.4 M parameters: a shared feature pyramid
at 1/2 .. 1/16 resolution; at 1/16, 1/8 and 1/4 it warps the second image's features by the upsampled
flow of the level above, builds a local correlation cost volume and predicts a residual flow; the 1/4
flow is upsampled bilinearly to full size. Training batches come from
`torchflow.SyntheticDrivingDataset(preset="random")` through a DataLoader with workers; every
`--eval-every` steps the network is scored with `torchflow.evaluation.metrics` (EPE, AAE, Fl-all over
`valid`) on fixed pairs of the paper preset (`VALIDATION_PAIRS`), rendered once and kept in memory.

Every step is a function of (seed, step) alone: batch j holds random-preset pairs j·B .. j·B + B - 1,
each batch serves `--reuse` consecutive steps, and the crops and flips of step s come from a generator
seeded by (seed, s). A checkpoint (model, optimiser, step, history, torch RNG state) therefore resumes
to exactly the parameters of an uninterrupted run on CPU.

Run from the repository root:

    python training_examples/train_flow.py --plot training_examples/train_flow.png
    torchflow evaluate --methods tvl1,training_examples/train_flow.py:method --size 320x240 ...

The method loads the checkpoint named by $TORCHFLOW_FLOWNET_CHECKPOINT (default
out/train_flow/checkpoint.pt).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F

import torchflow
from torchflow.data.dataset import worker_init
from torchflow.evaluation.metrics import aae, epe, fl_all
from torchflow.io.atomic import atomic_path, write_bytes_atomic
from torchflow.methods import Method

STRIDE = 16  # image sizes must be multiples of the coarsest pyramid level
# (sequence, first frame) of the validation pairs: every speed, every texture, plain and complex.
VALIDATION_PAIRS = (
    ("S1T1", 0), ("S1T1", 20), ("S2T2", 5), ("S2T3", 12), ("S3T3", 4), ("S3T4", 9), ("S4T4", 0),
    ("S4T1", 6), ("complex-S1T1", 0), ("complex-S1T4", 5), ("complex-S2T2", 3), ("complex-S3T1", 7),
    ("complex-S4T4", 0), ("complex-S4T3", 6),
)  # fmt: skip
LEVEL_WEIGHTS = (0.25, 0.5, 1.0)  # loss weights of the 1/16, 1/8 and full-size (from 1/4) flows
CHECKPOINT_ENV = "TORCHFLOW_FLOWNET_CHECKPOINT"
DEFAULT_CHECKPOINT = Path("out/train_flow/checkpoint.pt")
# Settings that define the training trajectory: a resumed run must not change them.
TRAJECTORY = (
    "size",
    "crop",
    "batch_size",
    "reuse",
    "steps",
    "lr",
    "warmup",
    "seed",
    "channels",
    "radius",
    "validation",
)


def _conv(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1), nn.LeakyReLU(0.1))


def warp(features: torch.Tensor, flow: torch.Tensor) -> torch.Tensor:
    """Sample (B, C, H, W) `features` at pixel (u, v) + flow (B, 2, H, W), pixel centres at +0.5, borders
    replicated (backward warping as in PWC-Net)."""
    _, _, height, width = features.shape
    v, u = torch.meshgrid(
        torch.arange(height, dtype=flow.dtype, device=flow.device),
        torch.arange(width, dtype=flow.dtype, device=flow.device),
        indexing="ij",
    )
    grid_u = (u + flow[:, 0] + 0.5) * (2.0 / width) - 1.0
    grid_v = (v + flow[:, 1] + 0.5) * (2.0 / height) - 1.0
    grid = torch.stack((grid_u, grid_v), -1)  # B×H×W×2
    return F.grid_sample(features, grid, mode="bilinear", padding_mode="border", align_corners=False)


def pixel_coordinates(height: int, width: int, *, dtype=torch.float32, device=None) -> torch.Tensor:
    """(1, 2, H, W) pixel-centre positions (u + 0.5, v + 0.5) scaled to [-1, 1] across the frame."""
    v = (torch.arange(height, dtype=dtype, device=device) + 0.5) * (2.0 / height) - 1.0
    u = (torch.arange(width, dtype=dtype, device=device) + 0.5) * (2.0 / width) - 1.0
    return torch.stack(torch.meshgrid(u, v, indexing="xy"))[None]


def correlation(f1: torch.Tensor, f2: torch.Tensor, radius: int) -> torch.Tensor:
    """(B, (2r+1)², H, W) cost volume: cosine similarity of f1 and f2 shifted by every (dx, dy) in [-r, r]²
    (the features unit-normalised per pixel, which keeps the costs in [-1, 1] from the first step)."""
    height, width = f1.shape[2:]
    f1, f2 = F.normalize(f1, dim=1), F.normalize(f2, dim=1)
    padded = F.pad(f2, (radius, radius, radius, radius))
    costs = [
        (f1 * padded[:, :, dy : dy + height, dx : dx + width]).sum(1)
        for dy in range(2 * radius + 1)
        for dx in range(2 * radius + 1)
    ]
    return torch.stack(costs, 1)


class FlowNet(nn.Module):
    """A small PWC-Net-style network: (B, 3, H, W) image pair in [0, 1] -> flows per level.

    Args:
        channels: feature channels of the pyramid levels 1/2, 1/4, 1/8, 1/16.
        radius: correlation search radius in pixels of each level.
    """

    def __init__(self, channels=(16, 32, 48, 64), radius: int = 3):
        super().__init__()
        if len(channels) != 4:
            raise ValueError(f"channels must give 4 levels, got {channels!r}")
        self.radius = radius
        sizes = (3, *channels)
        self.encoder = nn.ModuleList(
            nn.Sequential(_conv(sizes[k], sizes[k + 1], 2), _conv(sizes[k + 1], sizes[k + 1]))
            for k in range(4)
        )
        self.decoders = nn.ModuleList(
            nn.Sequential(
                _conv((2 * radius + 1) ** 2 + channels[k] + 4, 64),
                _conv(64, 48),
                _conv(48, 32),
                nn.Conv2d(32, 2, 3, 1, 1),
            )
            for k in (3, 2, 1)
        )
        for decoder in self.decoders:  # start from zero flow, the baseline the training must beat
            nn.init.zeros_(decoder[-1].weight)
            nn.init.zeros_(decoder[-1].bias)

    def forward(
        self, image1: torch.Tensor, image2: torch.Tensor, coords: torch.Tensor | None = None
    ) -> list[torch.Tensor]:
        """Flows at 1/16, 1/8 and full size, each (B, 2, h, w) in full-size pixels (u right, v down).

        Args:
            image1, image2: (B, 3, H, W) in [0, 1], H and W multiples of 16 (`predict` pads any size).
            coords: (B, 2, H, W) position of each pixel in its full frame (`pixel_coordinates`; default:
                the images are whole frames). In a driving camera the flow depends strongly on where a
                pixel is (the ground plane's flow is a function of position and speed), so the
                decoders see it, as in CoordConv (Liu et al., NeurIPS 2018).
        """
        if image1.shape != image2.shape or image1.dim() != 4 or image1.shape[1] != 3:
            raise ValueError(f"images must be (B, 3, H, W) of one shape, got {image1.shape}, {image2.shape}")
        if image1.shape[2] % STRIDE or image1.shape[3] % STRIDE:
            raise ValueError(f"image height and width must be multiples of {STRIDE}, got {image1.shape}")
        if coords is None:
            coords = pixel_coordinates(*image1.shape[2:], dtype=image1.dtype, device=image1.device)
        coords = coords.expand(image1.shape[0], -1, -1, -1)
        x = torch.cat((image1, image2)) - 0.5
        pyramid = []
        for stage in self.encoder:
            x = stage(x)
            pyramid.append(x)
        batch = image1.shape[0]
        flow, flows = None, []
        for decoder, level in zip(self.decoders, (3, 2, 1), strict=True):
            f1, f2 = pyramid[level][:batch], pyramid[level][batch:]
            if flow is None:
                flow = f1.new_zeros(batch, 2, *f1.shape[2:])
            else:
                flow = 2.0 * F.interpolate(flow, size=f1.shape[2:], mode="bilinear", align_corners=False)
            cost = correlation(f1, warp(f2, flow), self.radius)
            where = F.avg_pool2d(coords, 2 ** (level + 1))
            flow = flow + decoder(torch.cat((cost, f1, flow, where), 1))
            flows.append(flow * 2 ** (level + 1))
        full = F.interpolate(flows[-1], size=image1.shape[2:], mode="bilinear", align_corners=False)
        return [flows[0], flows[1], full]

    def predict(self, image1: torch.Tensor, image2: torch.Tensor) -> torch.Tensor:
        """(B, 2, H, W) full-size flow for (B, 3, H, W) images of any size (edge-padded to 16k)."""
        height, width = image1.shape[2:]
        coords = pixel_coordinates(height, width, dtype=image1.dtype, device=image1.device)
        pad = (0, -width % STRIDE, 0, -height % STRIDE)
        if any(pad):
            image1, image2, coords = (F.pad(t, pad, mode="replicate") for t in (image1, image2, coords))
        return self(image1, image2, coords)[-1][:, :, :height, :width]


def masked_epe(pred: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Mean end-point error over `valid` (B, H, W); differentiable also where pred == gt (eps in the root)."""
    error = ((pred - gt).pow(2).sum(1) + 1e-8).sqrt()
    return (error * valid).sum() / valid.sum().clamp(min=1)


def multiscale_loss(flows: list[torch.Tensor], gt: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Weighted EPE of every level against the ground truth averaged over valid pixels of each cell."""
    total = 0.0
    valid = valid.to(gt.dtype)[:, None]
    for flow, weight in zip(flows, LEVEL_WEIGHTS, strict=True):
        factor = gt.shape[-1] // flow.shape[-1]
        if factor == 1:
            level_gt, level_valid = gt, valid
        else:
            count = F.avg_pool2d(valid, factor)
            level_gt = F.avg_pool2d(gt * valid, factor) / count.clamp(min=1e-6)
            level_valid = (count > 0).to(gt.dtype)
        total = total + weight * masked_epe(flow, level_gt, level_valid[:, 0])
    return total


@dataclass
class Config:
    """Training settings (command-line flags of the same names, with - for _)."""

    size: tuple[int, int] = (240, 320)  # (H, W) of the rendered frames
    crop: tuple[int, int] = (128, 128)  # (H, W) of the training crops
    batch_size: int = 8
    reuse: int = 2  # consecutive steps served by one rendered batch, each with new crops and flips
    steps: int = 600
    lr: float = 1e-3
    warmup: int = 50  # linear warm-up steps before the cosine decay
    seed: int = 0
    channels: tuple[int, ...] = (16, 32, 48, 64)
    radius: int = 3
    eval_every: int = 100
    workers: int = 2
    threads: int = 1  # torch threads of the main (training) process
    device: str = "cpu"
    out: str = "out/train_flow"
    resume: bool = False
    stop_at: int | None = None  # stop (with a checkpoint) at this step, e.g. to resume later
    max_minutes: float | None = None  # stop (with a checkpoint) after this much wall time in this run
    progress: bool = True
    validation: tuple = VALIDATION_PAIRS


def learning_rate(config: Config, step: int) -> float:
    """Linear warm-up, then cosine decay to 0 at `config.steps`."""
    if step < config.warmup:
        return config.lr * (step + 1) / config.warmup
    progress = (step - config.warmup) / max(1, config.steps - config.warmup)
    return config.lr * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


class _Batches(torch.utils.data.Sampler):
    """Index lists of batches first .. last - 1: batch j is pairs j·B .. j·B + B - 1."""

    def __init__(self, first: int, last: int, batch_size: int):
        self.first, self.last, self.batch_size = first, last, batch_size

    def __iter__(self):
        for j in range(self.first, self.last):
            yield list(range(j * self.batch_size, (j + 1) * self.batch_size))

    def __len__(self) -> int:
        return self.last - self.first


def _loader(dataset, batch_sampler, workers: int):
    return torch.utils.data.DataLoader(
        dataset,
        batch_sampler=batch_sampler,
        num_workers=workers,
        worker_init_fn=worker_init,
        persistent_workers=workers > 0,
    )


def crops(batch: dict, config: Config, step: int) -> tuple[torch.Tensor, ...]:
    """(image1, image2, flow, valid, coords) crops of step `step`: positions and horizontal flips drawn
    from a generator seeded by (seed, step), so a resumed run draws the same ones. A flipped crop is a
    crop of the mirrored frame: u and the horizontal position change sign."""
    gen = torch.Generator().manual_seed(config.seed * 1_000_003 + step)
    height, width = batch["flow"].shape[2:]
    ch, cw = config.crop
    batch = {**batch, "coords": pixel_coordinates(height, width).expand(len(batch["flow"]), -1, -1, -1)}
    keys = ("image1", "image2", "flow", "valid", "coords")
    out = {key: [] for key in keys}
    for b in range(batch["flow"].shape[0]):
        top = int(torch.randint(height - ch + 1, (1,), generator=gen))
        left = int(torch.randint(width - cw + 1, (1,), generator=gen))
        flip = bool(torch.rand(1, generator=gen) < 0.5)
        for key in out:
            piece = batch[key][b, ..., top : top + ch, left : left + cw]
            out[key].append(piece.flip(-1) if flip else piece)
        if flip:
            for key in ("flow", "coords"):
                out[key][-1] = out[key][-1] * torch.tensor([-1.0, 1.0]).view(2, 1, 1)
    return tuple(torch.stack(out[key]) for key in keys)


def validation_set(config: Config) -> list[dict]:
    """The `config.validation` pairs of the paper preset at `config.size`, rendered once."""
    sequences = list(dict.fromkeys(name for name, _ in config.validation))
    dataset = torchflow.SyntheticDrivingDataset(
        preset="paper", sequences=sequences, size=tuple(config.size), supersample=1
    )
    index = {dataset.locate(i): i for i in range(len(dataset))}
    wanted = [index[(name, frame)] for name, frame in config.validation]
    loader = torch.utils.data.DataLoader(
        torch.utils.data.Subset(dataset, wanted),
        batch_size=1,
        num_workers=config.workers,
        worker_init_fn=worker_init,
    )
    return [{key: value[0] for key, value in sample.items() if key != "meta"} for sample in loader]


@torch.no_grad()
def evaluate(model: FlowNet, pairs: list[dict], device) -> dict[str, float]:
    """Mean over pairs of EPE, AAE and Fl-all over each pair's valid pixels, and the same for zero flow."""
    model.eval()
    totals = dict.fromkeys(("epe", "aae", "fl_all", "zero_epe", "zero_aae", "zero_fl_all"), 0.0)
    for pair in pairs:
        pred = model.predict(pair["image1"][None].to(device), pair["image2"][None].to(device))[0].cpu()
        for prefix, flow in (("", pred), ("zero_", torch.zeros_like(pred))):
            for name, metric in (("epe", epe), ("aae", aae), ("fl_all", fl_all)):
                totals[prefix + name] += float(metric(flow, pair["flow"], pair["valid"])) / len(pairs)
    model.train()
    return totals


def save_checkpoint(path: Path, model, optimizer, step: int, history: list, elapsed: float, config) -> None:
    """Write the checkpoint atomically (a temporary file, then a rename)."""
    state = {
        "model": model.state_dict(),
        "optimizer": optimizer.state_dict(),
        "step": step,
        "history": history,
        "elapsed_s": elapsed,
        "rng": torch.get_rng_state(),
        "config": asdict(config),
    }
    with atomic_path(path) as tmp:
        torch.save(state, tmp)


def _check_resume(config: Config, saved: dict) -> None:
    for name in TRAJECTORY:
        ours, theirs = getattr(config, name), saved[name]
        if (tuple(ours) if isinstance(ours, (list, tuple)) else ours) != (
            tuple(theirs) if isinstance(theirs, (list, tuple)) else theirs
        ):
            raise ValueError(f"--resume: {name} is {ours!r} but the checkpoint was trained with {theirs!r}")


def _check_config(config: Config) -> None:
    for name in ("size", "crop"):
        value = getattr(config, name)
        if len(value) != 2 or any(v <= 0 or v % STRIDE for v in value):
            raise ValueError(f"{name} must be two positive multiples of {STRIDE}, got {value!r}")
    if config.crop[0] > config.size[0] or config.crop[1] > config.size[1]:
        raise ValueError(f"crop {config.crop} must fit inside size {config.size}")
    for name in ("batch_size", "reuse", "steps", "eval_every", "threads", "warmup"):
        if getattr(config, name) < (0 if name == "warmup" else 1):
            raise ValueError(f"{name} must be positive, got {getattr(config, name)!r}")
    if config.workers < 0:
        raise ValueError(f"workers must be >= 0, got {config.workers}")


def train(config: Config) -> dict:
    """Train (or resume) as `config` says; return the final model, step, history, elapsed_s and out."""
    _check_config(config)
    torch.set_num_threads(config.threads)
    device = torch.device(config.device)
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    checkpoint = out / "checkpoint.pt"
    torch.manual_seed(config.seed)
    model = FlowNet(tuple(config.channels), config.radius).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    step, history, elapsed = 0, [], 0.0
    if config.resume and checkpoint.exists():
        saved = torch.load(checkpoint, map_location=device, weights_only=False)
        _check_resume(config, saved["config"])
        model.load_state_dict(saved["model"])
        optimizer.load_state_dict(saved["optimizer"])
        step, history, elapsed = saved["step"], saved["history"], saved["elapsed_s"]
        torch.set_rng_state(saved["rng"].cpu())
    stop = config.steps if config.stop_at is None else min(config.steps, config.stop_at)
    started = time.perf_counter()
    pairs = validation_set(config)
    if not history:
        history.append({"step": 0, "wall_s": 0.0, "train_epe": math.nan, **evaluate(model, pairs, device)})
    dataset = torchflow.SyntheticDrivingDataset(
        preset="random",
        outputs=("image1", "image2", "flow", "valid"),
        size=tuple(config.size),
        supersample=1,
        length=math.ceil(config.steps / config.reuse) * config.batch_size,
        seed=config.seed,
    )
    batches = _Batches(step // config.reuse, math.ceil(stop / config.reuse), config.batch_size)
    bar = _bar(config, step, stop)
    since_eval = []  # training-crop EPE of the steps since the last evaluation
    for batch in _loader(dataset, batches, config.workers) if step < stop else ():
        for _ in range(config.reuse - step % config.reuse):
            image1, image2, flow, valid, coords = (t.to(device) for t in crops(batch, config, step))
            for group in optimizer.param_groups:
                group["lr"] = learning_rate(config, step)
            flows = model(image1, image2, coords)
            loss = multiscale_loss(flows, flow, valid)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            step += 1
            since_eval.append(float(masked_epe(flows[-1].detach(), flow, valid.float())))
            bar.update(1)
            wall = elapsed + time.perf_counter() - started
            out_of_time = config.max_minutes is not None and wall - elapsed > 60 * config.max_minutes
            if step % config.eval_every == 0 or step == stop or out_of_time:
                record = {"step": step, "wall_s": wall, "train_epe": sum(since_eval) / len(since_eval)}
                history.append({**record, **evaluate(model, pairs, device)})
                since_eval = []
                bar.set_postfix_str(f"train EPE {record['train_epe']:.2f} val EPE {history[-1]['epe']:.2f}")
                save_checkpoint(checkpoint, model, optimizer, step, history, wall, config)
            if step == stop or out_of_time:
                break
        if step == stop or out_of_time:
            break
    bar.close()
    elapsed += time.perf_counter() - started
    if step > 0:
        save_checkpoint(checkpoint, model, optimizer, step, history, elapsed, config)
        write_history(out / "history.csv", history)
    return {"model": model, "step": step, "history": history, "elapsed_s": elapsed, "out": str(out)}


def _bar(config: Config, step: int, stop: int):
    from tqdm import tqdm

    return tqdm(total=stop, initial=step, disable=not config.progress, unit="step", file=sys.stderr)


def write_history(path: Path, history: list[dict]) -> None:
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(history[-1]))
    writer.writeheader()
    writer.writerows(history)
    write_bytes_atomic(path, text.getvalue().encode())


def plot_history(path: Path, history: list[dict], title: str = "") -> None:
    """Validation EPE (trained and zero flow) and training-crop EPE against steps, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [h["step"] for h in history]
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    left.plot(steps, [h["epe"] for h in history], "o-", label="validation EPE (network)")
    left.plot(steps, [h["zero_epe"] for h in history], "--", label="validation EPE (zero flow)")
    left.plot(steps[1:], [h["train_epe"] for h in history[1:]], ".-", label="training-crop EPE")
    left.set(xlabel="step", ylabel="EPE (px)", ylim=(0, None))
    left.legend()
    right.plot(steps, [h["fl_all"] for h in history], "o-", label="network")
    right.plot(steps, [h["zero_fl_all"] for h in history], "--", label="zero flow")
    right.set(xlabel="step", ylabel="validation Fl-all (%)", ylim=(0, None))
    right.legend()
    fig.suptitle(title)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    plt.close(fig)
    write_bytes_atomic(path, buffer.getvalue())


class TrainedFlowNet:
    """A torchflow method: (3, H, W) images -> (2, H, W) flow from a `train_flow.py` checkpoint.

    Args:
        checkpoint: the checkpoint file (default: $TORCHFLOW_FLOWNET_CHECKPOINT, else
            out/train_flow/checkpoint.pt); read on the first call.
    """

    def __init__(self, checkpoint: str | os.PathLike | None = None):
        self.checkpoint = checkpoint
        self._models: dict[str, FlowNet] = {}

    def path(self) -> Path:
        return Path(self.checkpoint or os.environ.get(CHECKPOINT_ENV) or DEFAULT_CHECKPOINT)

    def model(self, device) -> FlowNet:
        key = str(device)
        if key not in self._models:
            path = self.path()
            if not path.is_file():
                raise FileNotFoundError(
                    f"no flow network checkpoint at {path}: train one with training_examples/train_flow.py "
                    f"or set {CHECKPOINT_ENV}"
                )
            saved = torch.load(path, map_location=device, weights_only=False)
            model = FlowNet(tuple(saved["config"]["channels"]), saved["config"]["radius"])
            model.load_state_dict(saved["model"])
            self._models[key] = model.to(device).eval()
        return self._models[key]

    @torch.no_grad()
    def __call__(self, image1: torch.Tensor, image2: torch.Tensor) -> torch.Tensor:
        model = self.model(image1.device)
        return model.predict(image1[None].float(), image2[None].float())[0]


method = Method("flownet", TrainedFlowNet(), description="train_flow.py's FlowNet (PWC-Net-style, 0.4 M)")


def register(checkpoint: str | os.PathLike | None = None, name: str = "flownet") -> Method:
    """Register the trained network with `torchflow.methods` under `name` (replacing one of that name)."""
    from torchflow.methods import register_method

    return register_method(name, TrainedFlowNet(checkpoint), description=method.description, overwrite=True)


def _pair(text: str, flag: str) -> tuple[int, int]:
    """'WxH' -> (H, W)."""
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{flag} {text}: expected WIDTHxHEIGHT such as 320x240") from None
    return height, width


def parse_args(argv=None) -> Config:
    defaults = Config()
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--size", default="320x240", help="rendered frame WIDTHxHEIGHT (multiples of 16)")
    parser.add_argument("--crop", default="128x128", help="training crop WIDTHxHEIGHT (multiples of 16)")
    integers = ("batch_size", "reuse", "steps", "warmup", "seed", "radius", "eval_every", "workers")
    for name in (*integers, "threads"):
        parser.add_argument("--" + name.replace("_", "-"), type=int, default=getattr(defaults, name))
    parser.add_argument("--lr", type=float, default=defaults.lr)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--out", default=defaults.out, help="folder of checkpoint.pt, history.csv, plot")
    parser.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt if present")
    parser.add_argument("--stop-at", type=int, default=None, help="stop at this step (resumable)")
    parser.add_argument("--max-minutes", type=float, default=None, help="stop after this long (resumable)")
    parser.add_argument("--plot", default=None, help="PNG of the curves (default OUT/train_flow.png)")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    config = Config(
        size=_pair(args.size, "--size"),
        crop=_pair(args.crop, "--crop"),
        **{name: getattr(args, name) for name in ("batch_size", "reuse", "steps", "warmup", "seed")},
        **{name: getattr(args, name) for name in ("radius", "eval_every", "workers", "threads", "lr")},
        device=args.device,
        out=args.out,
        resume=args.resume,
        stop_at=args.stop_at,
        max_minutes=args.max_minutes,
        progress=not args.no_progress,
    )
    return config, args.plot


def main(argv=None) -> int:
    config, plot = parse_args(argv)
    state = train(config)
    history = state["history"]
    first, last = history[0], history[-1]
    pairs = math.ceil(state["step"] / config.reuse) * config.batch_size
    summary = {
        "steps": state["step"],
        "pairs_rendered": pairs,
        "crops_seen": state["step"] * config.batch_size,
        "wall_s": round(state["elapsed_s"], 1),
        "validation_pairs": len(config.validation),
        "zero_flow": {k: round(first["zero_" + k], 3) for k in ("epe", "aae", "fl_all")},
        "initial": {k: round(first[k], 3) for k in ("epe", "aae", "fl_all")},
        "final": {k: round(last[k], 3) for k in ("epe", "aae", "fl_all")},
    }
    print(json.dumps(summary))
    # No wall time in the picture: it is a function of the settings alone, the same on every run.
    title = f"{config.size[1]}x{config.size[0]}: {summary['steps']} steps, {pairs} pairs rendered, "
    title += f"seed {config.seed}"
    plot_history(Path(plot) if plot else Path(config.out) / "train_flow.png", history, title)
    return 0


if __name__ == "__main__":
    sys.exit(main())
