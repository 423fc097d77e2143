"""`torchflow bench ...`: one subcommand per benchmark, each with its own flags and defaults."""

from __future__ import annotations

import argparse
import sys

from torchflow.arguments import SUPERSAMPLES
from torchflow.errors import UserError
from torchflow.tools.cli_args import (
    add_cases,
    add_device,
    add_repeats,
    add_size,
    command,
    library_default,
    names,
    numbers,
)

__all__ = [
    "DeprecatedAlias",
    "add_bench",
    "cmd_bench_accuracy",
    "cmd_bench_dataset",
    "cmd_bench_export",
    "cmd_bench_factors",
    "cmd_bench_flow",
    "cmd_bench_images",
    "cmd_bench_people",
    "cmd_bench_raster",
    "cmd_bench_silhouettes",
    "cmd_bench_tracks",
]

SUPERSAMPLE_HELP = f"image supersampling factor: {', '.join(map(str, SUPERSAMPLES))}"


class DeprecatedAlias(argparse.Action):
    """An old flag kept one release: stores its value under the new flag's destination and says on stderr
    that the new flag replaces it."""

    def __init__(self, option_strings, dest, new: str, **kwargs):
        self.new = new
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        print(
            f"{parser.prog}: warning: {option_string} is deprecated and goes in the next release; use "
            f"{self.new}",
            file=sys.stderr,
        )
        setattr(namespace, self.dest, values)


def cmd_bench_raster(args) -> int:
    """`torchflow bench raster`."""
    from torchflow.tools import bench_raster

    cases = names(args.cases, "cases", bench_raster.RASTER_CASES)
    bench_raster.bench_raster(
        cases,
        args.repeats,
        args.device,
        with_open3d=not args.no_open3d,
        size=args.size,
        scene=args.scene,
        frame=args.frame,
    )
    return 0


def cmd_bench_flow(args) -> int:
    """`torchflow bench flow`."""
    from torchflow.scene.presets import PAPER_SEQUENCES
    from torchflow.tools import bench

    bench.bench_flow(names(args.cases, "cases", PAPER_SEQUENCES), args.repeats, args.device,
                     size=args.size, baseline=args.baseline)  # fmt: skip
    return 0


def cmd_bench_silhouettes(args) -> int:
    """`torchflow bench silhouettes`."""
    from torchflow.scene.presets import PAPER_SEQUENCES
    from torchflow.tools import bench

    cases = names(args.cases, "cases", PAPER_SEQUENCES)
    bench.bench_silhouettes(cases, args.repeats, args.device, size=args.size)
    return 0


def cmd_bench_images(args) -> int:
    """`torchflow bench images`."""
    from torchflow.render.image import SUPERSAMPLE_MODES
    from torchflow.scene.presets import PAPER_SEQUENCES
    from torchflow.tools import bench

    cases = names(args.cases, "cases", PAPER_SEQUENCES)
    supersamples = numbers(args.supersample, "--supersample", int)
    sigmas = numbers(args.filter_sigma, "--filter-sigma", float)
    modes = names(args.mode, "modes", SUPERSAMPLE_MODES)
    if args.all_pairs:
        if len(supersamples) != 1 or len(sigmas) != 1:
            raise UserError(
                f"--all-pairs takes one --supersample and one --filter-sigma value, got --supersample "
                f"{args.supersample} and --filter-sigma {args.filter_sigma}"
            )
        bench.bench_images_all_pairs(cases, supersamples[0], sigmas[0], args.device, size=args.size,
                                     modes=modes)  # fmt: skip
    else:
        bench.bench_images(cases, supersamples, sigmas, args.repeats, args.device, size=args.size,
                           modes=modes)  # fmt: skip
    return 0


def cmd_bench_dataset(args) -> int:
    """`torchflow bench dataset`."""
    from torchflow.scene.random_content import RANGES
    from torchflow.tools import bench_loader

    presets = names(args.preset, "preset", bench_loader.PRESETS)
    ranges = {}  # the dataset's own RandomRanges unless --ranges names some
    if args.ranges is not None:
        if "random" not in presets:
            raise UserError(f"--ranges {args.ranges} applies to --preset random, not --preset {args.preset}")
        ranges["ranges"] = names(args.ranges, "ranges", RANGES)
    bench_loader.bench_datasets(presets, args.supersample, args.repeats, batch_size=args.batch_size,
                                workers=args.workers, size=args.size, clip=args.clip,
                                device=args.device, **ranges)  # fmt: skip
    return 0


def cmd_bench_export(args) -> int:
    """`torchflow bench export`."""
    from torchflow.data.export import FLOW_FORMATS
    from torchflow.scene.presets import PAPER_SEQUENCES
    from torchflow.tools.bench_export import bench_export

    cases = names(args.cases, "cases", PAPER_SEQUENCES)
    formats = [name for name in FLOW_FORMATS if name in names(args.formats, "formats", FLOW_FORMATS)]
    bench_export(cases, formats, args.supersample, args.repeats, args.device, size=args.size)
    return 0


def cmd_bench_factors(args) -> int:
    """`torchflow bench factors`."""
    from torchflow.scene.presets import PAPER_SEQUENCES
    from torchflow.tools.bench_factors import FACTORS, bench_factors

    cases = names(args.cases, "cases", PAPER_SEQUENCES)
    factors = names(args.factors, "factors", FACTORS)
    bench_factors(cases, factors, args.repeats, args.device, size=args.size, supersample=args.supersample)
    return 0


def cmd_bench_accuracy(args) -> int:
    """`torchflow bench accuracy`."""
    from torchflow.scene.presets import PAPER_SEQUENCES
    from torchflow.tools.accuracy import accuracy_report

    sequences = names(args.cases, "cases", PAPER_SEQUENCES)
    accuracy_report(args.out, sequences=sequences, repeats=args.repeats, quick=args.quick, device=args.device)
    return 0


def cmd_bench_tracks(args) -> int:
    """`torchflow bench tracks`."""
    from torchflow.scene.presets import PAPER_SEQUENCES
    from torchflow.tools import bench_tracks

    cases = names(args.cases, "cases", (*PAPER_SEQUENCES, "random"))
    counts = numbers(args.counts, "--counts", int)
    bench_tracks.bench_tracks(cases, counts, args.repeats, args.device, size=args.size, frames=args.frames)
    return 0


def cmd_bench_people(args) -> int:
    """`torchflow bench people`."""
    from torchflow.tools.bench_people import bench_people

    bench_people(args.scene, numbers(args.frames, "--frames", int), args.repeats, args.device, size=args.size)
    return 0


def _add_bench_people(sub) -> None:
    """`bench people`."""
    from torchflow.tools.bench_people import FRAMES, SCENE

    what = "time a pair of a scene with people, deforming, against the same scene with deformation off"
    people = command(sub, "people", what, cmd_bench_people)
    people.add_argument("--scene", default=SCENE, metavar="FILE", help="a scene file with people")
    people.add_argument("--frames", default=",".join(map(str, FRAMES)), metavar="N,...",
                        help="first frames of the pairs timed")  # fmt: skip
    add_repeats(people, 5, "timed rounds, each timing both scenes once")
    add_size(people)
    add_device(people)


def _add_bench_raster(sub) -> None:
    """`bench raster`."""
    from torchflow.tools.bench_raster import RASTER_CASES

    raster = command(
        sub, "raster", "time the rasteriser on the demo view, subdivided to more triangles", cmd_bench_raster
    )
    add_cases(raster, RASTER_CASES, "triangle counts of the demo view")
    add_repeats(raster, 20)
    add_size(raster)
    add_device(raster)
    raster.add_argument("--no-open3d", action="store_true", help="skip the Open3D peer even if installed")
    raster.add_argument(
        "--scene", metavar="FILE", help="time a frame of this scene file instead of the demo view's cases"
    )
    raster.add_argument("--frame", type=int, default=0, help="with --scene: the frame (default: 0)")


def _add_bench_flow(sub) -> None:
    """`bench flow`."""
    from torchflow.scene.presets import KITTI_BASELINE
    from torchflow.tools.bench import FLOW_CASES

    what = "time render_pair (flow, mask) on the first pair of paper sequences, mono and stereo"
    flow = command(sub, "flow", what, cmd_bench_flow)
    add_cases(flow, FLOW_CASES, "paper sequences")
    add_repeats(flow, 20)
    add_size(flow)
    add_device(flow)
    flow.add_argument("--baseline", type=float, default=KITTI_BASELINE, metavar="M",
                      help="stereo baseline of the stereo pair, metres")  # fmt: skip


def _add_bench_silhouettes(sub) -> None:
    """`bench silhouettes`."""
    from torchflow.tools.bench import FLOW_CASES

    silhouettes = command(
        sub, "silhouettes", "time the antialias (silhouette gradient) pass on frame 0 of paper sequences",
        cmd_bench_silhouettes,
    )  # fmt: skip
    add_cases(silhouettes, FLOW_CASES, "paper sequences")
    add_repeats(silhouettes, 20)
    add_size(silhouettes)
    add_device(silhouettes)


def _add_bench_images(sub) -> None:
    """`bench images`."""
    from torchflow.tools.bench import IMAGE_CASES

    images = command(
        sub, "images",
        "back-warp NRMSE and ms per pair for each image supersampling factor and anti-aliasing filter",
        cmd_bench_images, arguments={"supersamples": "--supersample", "filter_sigmas": "--filter-sigma",
                                     "modes": "--mode"},
    )  # fmt: skip
    add_cases(images, IMAGE_CASES, "paper sequences")
    images.add_argument("--supersample", default="1,2,4", metavar="K,...", help="supersampling factors")
    images.add_argument(
        "--filter-sigma", default="0,0.8", metavar="SIGMA,...",
        help="sigmas in pixels of the Gaussian anti-aliasing filter of the images",
    )  # fmt: skip
    images.add_argument(
        "--blur", dest="filter_sigma", action=DeprecatedAlias, new="--filter-sigma", default=None,
        metavar="SIGMA,...", help="deprecated, goes in the next release: the old name of --filter-sigma",
    )  # fmt: skip
    images.add_argument(
        "--mode", default="adaptive,full", metavar="MODE,...",
        help="supersampling modes for k > 1: adaptive (only where a pixel holds a change of surface), full",
    )  # fmt: skip
    images.add_argument(
        "--all-pairs", action="store_true",
        help="mean NRMSE over every pair of each sequence (one --supersample, one --filter-sigma; "
        "--repeats unused)",
    )  # fmt: skip
    add_repeats(images, 3, "timed runs per setting")
    add_size(images)
    add_device(images)


def _add_bench_dataset(sub) -> None:
    """`bench dataset`."""
    from torchflow.data.dataset import SyntheticDrivingDataset
    from torchflow.tools.bench_loader import CLIP

    dataset = command(
        sub, "dataset", "pairs/s of SyntheticDrivingDataset through a DataLoader and on one thread alone; "
        f"in the same run at supersample 1, full supersample 2 and in clips (of {CLIP} frames unless --clip)",
        cmd_bench_dataset,
    )  # fmt: skip
    dataset.add_argument(
        "--preset", default=library_default(SyntheticDrivingDataset, "preset"), metavar="NAME,...",
        help="the dataset's presets, comma-separated, each measured in turn: paper, random",
    )  # fmt: skip
    dataset.add_argument(
        "--supersample", type=int, default=library_default(SyntheticDrivingDataset, "supersample"),
        metavar="K",
        help="image supersampling of the default figures and of the clips (SyntheticDrivingDataset's own: "
        f"{', '.join(map(str, SUPERSAMPLES))})",
    )  # fmt: skip
    add_repeats(dataset, 20, "timed batches")
    dataset.add_argument("--batch-size", type=int, default=4, metavar="N", help="pairs (or clips) per batch")
    dataset.add_argument("--workers", type=int, default=2, metavar="N", help="DataLoader worker processes")
    dataset.add_argument(
        "--clip", type=int, default=CLIP, metavar="N", help="frames of a sample in the clip mode"
    )
    dataset.add_argument(
        "--ranges", default=None, metavar="NAME,...",
        help="--preset random: measure it with each of these RandomRanges (default, classic: no street "
        "content, full: all of it; torchflow.scene.random_content), then time a pair of each against the "
        "first, alternated on one thread",
    )  # fmt: skip
    add_size(dataset)
    add_device(dataset)


def _add_bench_export(sub) -> None:
    """`bench export`."""
    from torchflow.data.export import FLOW_FORMATS
    from torchflow.data.export import export as run_export
    from torchflow.tools.bench_export import CASES

    export = command(
        sub, "export", "time the export of whole paper sequences against rendering their pairs one by one",
        cmd_bench_export,
    )  # fmt: skip
    add_cases(export, CASES, "paper sequences")
    formats = ",".join(FLOW_FORMATS)
    export.add_argument("--formats", default=formats, help=f"comma-separated flow formats, from {formats}")
    export.add_argument(
        "--supersample", type=int, default=library_default(run_export, "supersample"), metavar="K",
        help=SUPERSAMPLE_HELP + " (the export's own default)",
    )  # fmt: skip
    add_repeats(export, 3, "rounds, each timing the four ways once")
    add_size(export)
    add_device(export)


def _add_bench_factors(sub) -> None:
    """`bench factors`."""
    from torchflow.tools.bench_factors import CASES, FACTORS, bench_factors

    factors = command(
        sub, "factors",
        f"time a pair with image-formation factors on ({', '.join(FACTORS)}) beside the plain pair",
        cmd_bench_factors,
    )  # fmt: skip
    add_cases(factors, CASES, "paper sequences")
    factors.add_argument(
        "--factors", default=",".join(FACTORS), metavar="NAME,...",
        help=f"factors at their default strength, from {','.join(FACTORS)}",
    )  # fmt: skip
    factors.add_argument(
        "--supersample", type=int, default=library_default(bench_factors, "supersample"), metavar="K",
        help=SUPERSAMPLE_HELP,
    )  # fmt: skip
    add_repeats(factors, 3, "rounds, each timing the plain pair and every factor once")
    add_size(factors)
    add_device(factors)


def _add_bench_accuracy(sub) -> None:
    """`bench accuracy`."""
    from torchflow.tools.accuracy import accuracy_report

    accuracy = command(
        sub, "accuracy", "report ground-truth error against run time over precision, supersampling, "
        "resolution and occlusion tolerance", cmd_bench_accuracy,
    )  # fmt: skip
    add_cases(accuracy, library_default(accuracy_report, "sequences"), "paper sequences")
    add_repeats(accuracy, 5, "timed runs per setting")
    accuracy.add_argument("--quick", action="store_true", help="leave out the 1280x960 setting")
    accuracy.add_argument(
        "--out", default="out/accuracy", metavar="DIR",
        help="folder (created) for accuracy.md, accuracy.csv and accuracy.png",
    )  # fmt: skip
    add_device(accuracy)


def _add_bench_tracks(sub) -> None:
    """`bench tracks`."""
    from torchflow.tools.bench_tracks import CASES, COUNTS, FRAMES

    tracks = command(
        sub, "tracks", "ms per frame of point tracks (render_tracks) beside a flow mask (render_pair)",
        cmd_bench_tracks,
    )  # fmt: skip
    add_cases(tracks, CASES, "paper sequences or random (the random preset's clip 0)")
    tracks.add_argument(
        "--counts", default=",".join(map(str, COUNTS)), metavar="N,...", help="numbers of queries"
    )
    tracks.add_argument("--frames", type=int, default=FRAMES, metavar="T", help="frames tracked")
    add_repeats(tracks, 3)
    add_size(tracks)
    add_device(tracks)


def add_bench(sub) -> None:
    """The `bench` subcommand and its benchmarks."""
    bench = command(
        sub,
        "bench",
        "benchmarks: raster, flow, silhouettes, images, dataset, export, factors, accuracy, tracks, people",
    )
    kinds = bench.add_subparsers(dest="what", required=True, metavar="BENCHMARK")
    for add in (_add_bench_raster, _add_bench_flow, _add_bench_silhouettes, _add_bench_images,
                _add_bench_dataset, _add_bench_export, _add_bench_factors, _add_bench_accuracy,
                _add_bench_tracks, _add_bench_people):  # fmt: skip
        add(kinds)
