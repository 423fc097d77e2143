"""`torchflow bench ...`: one subcommand per benchmark, each with its own flags and defaults."""

from __future__ import annotations

from torchflow.errors import UserError
from torchflow.tools.cli_args import (
    PAPER_HINT,
    _add_cases,
    _add_device,
    _add_repeats,
    _add_size,
    _command,
    _names,
    _numbers,
    library_default,
)


def cmd_bench_raster(args) -> int:
    from torchflow.tools import bench

    cases = _names(args.cases, bench.RASTER_CASES, "--cases", ",".join(bench.RASTER_CASES))
    bench.bench_raster(cases, args.repeats, args.device, with_open3d=not args.no_open3d, size=args.size)
    return 0


def cmd_bench_flow(args) -> int:
    from torchflow.scene.presets import PAPER_SEQUENCES
    from torchflow.tools import bench

    if not 0 < args.baseline < float("inf"):
        raise UserError(f"--baseline {args.baseline}: must be a positive number of metres")
    bench.bench_flow(_names(args.cases, PAPER_SEQUENCES, "--cases", PAPER_HINT), args.repeats, args.device,
                     size=args.size, baseline=args.baseline)  # fmt: skip
    return 0


def cmd_bench_silhouettes(args) -> int:
    from torchflow.scene.presets import PAPER_SEQUENCES
    from torchflow.tools import bench

    cases = _names(args.cases, PAPER_SEQUENCES, "--cases", PAPER_HINT)
    bench.bench_silhouettes(cases, args.repeats, args.device, size=args.size)
    return 0


def cmd_bench_images(args) -> int:
    from torchflow.render.image import SUPERSAMPLE_MODES
    from torchflow.scene.presets import PAPER_SEQUENCES
    from torchflow.tools import bench

    cases = _names(args.cases, PAPER_SEQUENCES, "--cases", PAPER_HINT)
    supersamples = _numbers(args.supersample, "--supersample", int)
    sigmas = _numbers(args.blur, "--blur", float)
    modes = _names(args.mode, SUPERSAMPLE_MODES, "--mode", "adaptive,full")
    if args.all_pairs:
        if len(supersamples) != 1 or len(sigmas) != 1:
            raise UserError(
                f"--all-pairs takes one --supersample and one --blur value, got --supersample "
                f"{args.supersample} and --blur {args.blur}"
            )
        bench.bench_images_all_pairs(cases, supersamples[0], sigmas[0], args.device, size=args.size,
                                     modes=modes)  # fmt: skip
    else:
        bench.bench_images(cases, supersamples, sigmas, args.repeats, args.device, size=args.size,
                           modes=modes)  # fmt: skip
    return 0


def cmd_bench_dataset(args) -> int:
    from torchflow.tools import bench_loader

    bench_loader.bench_dataset(args.preset, args.supersample, args.repeats, batch_size=args.batch_size,
                               workers=args.workers, size=args.size, clip=args.clip)  # fmt: skip
    return 0


def cmd_bench_export(args) -> int:
    from torchflow.data.export import parse_formats
    from torchflow.scene.presets import PAPER_SEQUENCES
    from torchflow.tools.bench_export import bench_export

    cases = _names(args.cases, PAPER_SEQUENCES, "--cases", PAPER_HINT)
    formats = parse_formats([name.strip() for name in args.formats.split(",") if name.strip()])
    bench_export(cases, formats, args.supersample, args.repeats, args.device, size=args.size)
    return 0


def cmd_bench_factors(args) -> int:
    from torchflow.scene.presets import PAPER_SEQUENCES
    from torchflow.tools.bench_factors import FACTORS, bench_factors

    cases = _names(args.cases, PAPER_SEQUENCES, "--cases", PAPER_HINT)
    factors = _names(args.factors, FACTORS, "--factors", ",".join(FACTORS))
    bench_factors(cases, factors, args.repeats, args.device, size=args.size, supersample=args.supersample)
    return 0


def cmd_bench_accuracy(args) -> int:
    from torchflow.scene.presets import PAPER_SEQUENCES
    from torchflow.tools.accuracy import accuracy_report

    sequences = _names(args.cases, PAPER_SEQUENCES, "--cases", PAPER_HINT)
    accuracy_report(args.out, sequences=sequences, repeats=args.repeats, quick=args.quick)
    return 0


def _add_bench_raster(sub) -> None:
    from torchflow.tools.bench import RASTER_CASES

    raster = _command(
        sub, "raster", "time the rasteriser on the demo view, subdivided to more triangles", cmd_bench_raster
    )
    _add_cases(raster, RASTER_CASES, "triangle counts of the demo view")
    _add_repeats(raster, 20)
    _add_size(raster)
    _add_device(raster)
    raster.add_argument("--no-open3d", action="store_true", help="skip the Open3D peer even if installed")


def _add_bench_flow(sub) -> None:
    from torchflow.scene.presets import KITTI_BASELINE
    from torchflow.tools.bench import FLOW_CASES

    what = "time render_pair (flow, mask) on the first pair of paper sequences, mono and stereo"
    flow = _command(sub, "flow", what, cmd_bench_flow)
    _add_cases(flow, FLOW_CASES, "paper sequences")
    _add_repeats(flow, 20)
    _add_size(flow)
    _add_device(flow)
    flow.add_argument("--baseline", type=float, default=KITTI_BASELINE, metavar="M",
                      help="stereo baseline of the stereo pair, metres")  # fmt: skip


def _add_bench_silhouettes(sub) -> None:
    from torchflow.tools.bench import FLOW_CASES

    silhouettes = _command(
        sub, "silhouettes", "time the antialias (silhouette gradient) pass on frame 0 of paper sequences",
        cmd_bench_silhouettes,
    )  # fmt: skip
    _add_cases(silhouettes, FLOW_CASES, "paper sequences")
    _add_repeats(silhouettes, 20)
    _add_size(silhouettes)
    _add_device(silhouettes)


def _add_bench_images(sub) -> None:
    from torchflow.tools.bench import IMAGE_CASES

    images = _command(
        sub, "images", "back-warp NRMSE and ms per pair for each image supersampling factor and blur",
        cmd_bench_images,
    )  # fmt: skip
    _add_cases(images, IMAGE_CASES, "paper sequences")
    images.add_argument("--supersample", default="1,2,4", metavar="K,...", help="supersampling factors")
    images.add_argument("--blur", default="0,0.8", metavar="SIGMA,...", help="Gaussian blur sigmas in pixels")
    images.add_argument(
        "--mode", default="adaptive,full", metavar="MODE,...",
        help="supersampling modes for k > 1: adaptive (only where a pixel holds a change of surface), full",
    )  # fmt: skip
    images.add_argument(
        "--all-pairs", action="store_true",
        help="mean NRMSE over every pair of each sequence (one --supersample, one --blur; --repeats unused)",
    )  # fmt: skip
    _add_repeats(images, 3, "timed runs per setting")
    _add_size(images)
    _add_device(images)


def _add_bench_dataset(sub) -> None:
    from torchflow.data.dataset import SyntheticDrivingDataset
    from torchflow.tools.bench_loader import CLIP

    dataset = _command(
        sub, "dataset", "pairs/s of SyntheticDrivingDataset through a DataLoader and on one thread alone; "
        f"in the same run at supersample 1, full supersample 2 and in clips (of {CLIP} frames unless --clip)",
        cmd_bench_dataset,
    )  # fmt: skip
    dataset.add_argument(
        "--preset", default=library_default(SyntheticDrivingDataset, "preset"), choices=["paper", "random"],
        help="the dataset's preset",
    )  # fmt: skip
    dataset.add_argument(
        "--supersample", type=int, default=library_default(SyntheticDrivingDataset, "supersample"),
        choices=[1, 2, 4],
        help="image supersampling of the default figures and of the clips (SyntheticDrivingDataset's own)",
    )  # fmt: skip
    _add_repeats(dataset, 20, "timed batches")
    dataset.add_argument("--batch-size", type=int, default=4, metavar="N", help="pairs (or clips) per batch")
    dataset.add_argument("--workers", type=int, default=2, metavar="N", help="DataLoader worker processes")
    dataset.add_argument(
        "--clip", type=int, default=CLIP, metavar="N", help="frames of a sample in the clip mode"
    )
    _add_size(dataset)


def _add_bench_export(sub) -> None:
    from torchflow.data.export import FLOW_FORMATS
    from torchflow.data.export import export as run_export
    from torchflow.tools.bench_export import CASES

    export = _command(
        sub, "export", "time the export of whole paper sequences against rendering their pairs one by one",
        cmd_bench_export,
    )  # fmt: skip
    _add_cases(export, CASES, "paper sequences")
    formats = ",".join(FLOW_FORMATS)
    export.add_argument("--formats", default=formats, help=f"comma-separated flow formats, from {formats}")
    export.add_argument(
        "--supersample", type=int, default=library_default(run_export, "supersample"), choices=[1, 2, 4],
        help="image supersampling factor (the export's own default)",
    )  # fmt: skip
    _add_repeats(export, 3, "rounds, each timing the four ways once")
    _add_size(export)
    _add_device(export)


def _add_bench_factors(sub) -> None:
    from torchflow.tools.bench_factors import CASES, FACTORS, bench_factors

    factors = _command(
        sub, "factors",
        f"time a pair with image-formation factors on ({', '.join(FACTORS)}) beside the plain pair",
        cmd_bench_factors,
    )  # fmt: skip
    _add_cases(factors, CASES, "paper sequences")
    factors.add_argument(
        "--factors", default=",".join(FACTORS), metavar="NAME,...",
        help=f"factors at their default strength, from {','.join(FACTORS)}",
    )  # fmt: skip
    factors.add_argument(
        "--supersample", type=int, default=library_default(bench_factors, "supersample"), choices=[1, 2, 4],
        help="image supersampling factor",
    )  # fmt: skip
    _add_repeats(factors, 3, "rounds, each timing the plain pair and every factor once")
    _add_size(factors)
    _add_device(factors)


def _add_bench_accuracy(sub) -> None:
    from torchflow.tools.accuracy import accuracy_report

    accuracy = _command(
        sub, "accuracy", "report ground-truth error against run time over precision, supersampling, "
        "resolution and occlusion tolerance", cmd_bench_accuracy,
    )  # fmt: skip
    _add_cases(accuracy, library_default(accuracy_report, "sequences"), "paper sequences")
    _add_repeats(accuracy, 5, "timed runs per setting")
    accuracy.add_argument("--quick", action="store_true", help="leave out the 1280x960 setting")
    accuracy.add_argument(
        "--out", default="out/accuracy", metavar="DIR",
        help="folder (created) for accuracy.md, accuracy.csv and accuracy.png",
    )  # fmt: skip


def _add_bench(sub) -> None:
    bench = _command(
        sub, "bench", "benchmarks: raster, flow, silhouettes, images, dataset, export, factors, accuracy"
    )
    kinds = bench.add_subparsers(dest="what", required=True, metavar="BENCHMARK")
    for add in (_add_bench_raster, _add_bench_flow, _add_bench_silhouettes, _add_bench_images,
                _add_bench_dataset, _add_bench_export, _add_bench_factors, _add_bench_accuracy):  # fmt: skip
        add(kinds)
