"""`torchflow preview` (a scene and its flow as a video) and `torchflow sheet` (a contact sheet of random
samples): the flags of `torchflow.tools.preview.write_preview` and `torchflow.tools.sheet.write_sheet`.

Both write one file given by --out (its destination is the library's `path`, so that `check_out`'s
folder rule does not apply to it: --out is a file here).
"""

from __future__ import annotations

from torchflow.tools.cli_args import add_progress, command, names

__all__ = ["add_preview", "add_sheet", "cmd_preview", "cmd_sheet"]


def cmd_preview(args) -> int:
    """`torchflow preview`: `write_preview` of the scene SCENE names (`preview_scene`); one summary line."""
    from torchflow.scene.random_content import named_ranges
    from torchflow.tools.preview import PANELS, preview_scene, write_preview

    panels = names(args.panels, "panels", PANELS)
    scene, first, pairs = preview_scene(args.scene, args.size, args.frames, named_ranges(args.ranges))
    result = write_preview(scene, args.path, first=first, pairs=pairs, fps=args.fps, panels=panels,
                           max_flow=args.max_flow, progress_bar=not args.no_progress)  # fmt: skip
    print(
        f"wrote {result['path']}: {result['frames']} frames of {args.scene} (from frame {first}) at "
        f"{result['width']}x{result['height']}, {result['fps']:g} fps, panels {','.join(panels)}; flow "
        f"colours at one scale for the whole video, full saturation at {result['max_flow']:.2f} px"
    )
    return 0


def cmd_sheet(args) -> int:
    """`torchflow sheet`: `write_sheet`; prints the number of distinct classes over the samples."""
    from torchflow.scene.random_content import named_ranges
    from torchflow.tools.sheet import class_summary, write_sheet

    result = write_sheet(args.path, args.samples, seed=args.seed, ranges=named_ranges(args.ranges),
                         size=args.size, columns=args.columns,
                         progress_bar=not args.no_progress)  # fmt: skip
    print(class_summary(result, args.seed, args.ranges))
    return 0


def _add_ranges(parser) -> None:
    from torchflow.scene.random_content import RANGES

    parser.add_argument(
        "--ranges", default="default", choices=RANGES,
        help="the random preset's RandomRanges: default (RandomRanges()), classic (every street-content "
        "draw off) or full (every one on; torchflow.scene.random_content)",
    )  # fmt: skip


def add_preview(sub) -> None:
    """The `preview` subcommand."""
    from torchflow.tools.preview import RANDOM_PAIRS

    preview = command(
        sub, "preview",
        "write a scene's frames and their flow (and class map) side by side as a video (.mp4 H.264 or "
        ".gif); needs the video extra: pip install 'torchflow[video]'",
        cmd_preview, arguments={"path": "--out", "pairs": "--frames", "scene": "SCENE"},
    )  # fmt: skip
    preview.add_argument(
        "scene", metavar="SCENE",
        help="a paper sequence (S1T1, complex-S4T4, S4T4+fog), random:SEED[:INDEX] (a clip of the random "
        "preset) or a scene file (.toml)",
    )  # fmt: skip
    preview.add_argument("--out", dest="path", required=True, metavar="FILE", help="the video: .mp4 or .gif")
    preview.add_argument(
        "--panels", default="image,flow", metavar="LIST",
        help="comma-separated panels, left to right: image, flow, class",
    )  # fmt: skip
    preview.add_argument(
        "--frames", type=int, default=None, metavar="N",
        help=f"video frames (pairs); default every pair of the scene ({RANDOM_PAIRS} for random:)",
    )  # fmt: skip
    preview.add_argument(
        "--fps", type=float, default=None, metavar="F", help="frames per second (default the scene's)"
    )
    preview.add_argument(
        "--size", default=None, metavar="WxH",
        help="frame width x height of each panel (default 640x480; a scene file's own)",
    )  # fmt: skip
    preview.add_argument(
        "--max-flow", type=float, default=None, metavar="PX",
        help="flow magnitude of full colour saturation (default the largest valid one of the video)",
    )  # fmt: skip
    _add_ranges(preview)
    add_progress(preview)


def add_sheet(sub) -> None:
    """The `sheet` subcommand."""
    sheet = command(
        sub, "sheet",
        "write a contact sheet of random samples (image, flow colours, class map) and count their classes",
        cmd_sheet, arguments={"path": "--out"},
    )  # fmt: skip
    sheet.add_argument("--out", dest="path", required=True, metavar="FILE", help="the sheet: a .png")
    sheet.add_argument("--samples", type=int, default=16, metavar="N", help="samples 0 .. N - 1")
    sheet.add_argument("--seed", type=int, default=0, metavar="S", help="the random preset's dataset seed")
    sheet.add_argument("--columns", type=int, default=2, metavar="N", help="samples to a row")
    sheet.add_argument(
        "--size", default="160x120", metavar="WxH", help="width x height of each panel (rendered so)"
    )
    _add_ranges(sheet)
    add_progress(sheet)
