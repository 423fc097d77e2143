"""Export the paper's sequences to a folder laid out like MPI Sintel (Butler et al., ECCV 2012).

Layout, with k the frame number from 0 and pair k the frames (k, k + step), step 1 unless chosen:

    DIR/<sequence>/image/frame_<k>.png       8-bit RGB of every frame a pair holds (k = 0 .. F - 1 for step 1)
    DIR/<sequence>/flow/frame_<k>.flo        forward flow of pair k, Middlebury .flo (invalid -> unknown)
    DIR/<sequence>/flow_kitti/frame_<k>.png  the same, KITTI 16-bit PNG with its valid channel
    DIR/<sequence>/flow_exr/frame_<k>.exr    the same, OpenEXR u, v (float32, NaN invalid; not compressed)
    DIR/<sequence>/flow_viz/frame_<k>.png    the same, Middlebury colour wheel (8-bit RGB)
    DIR/<sequence>/depth/frame_<k>.exr       camera z of frame k, OpenEXR channel Z (float32, +inf sky)
    DIR/<sequence>/mask/frame_<k>.png        uint8 mask codes of pair k (`torchflow.truth.flow`, 0 = valid)
    DIR/<sequence>/object_id/frame_<k>.png   uint16 object id + 1 of frame k (0 = sky)
    DIR/<sequence>/camera.json               K, width, height, fps and world_T_camera (4×4) per frame
    DIR/settings.json                        preset, width, height, supersample and step of every file in DIR
                                             (and baseline, seed where given)
    DIR/manifest.json                        every file with its sequence, frame and kind

and, where `outputs` asks for them (`torchflow.data.export_outputs`, whose `STEREO_EXPORTS` need a
`baseline`):

    DIR/<sequence>/disp_0/frame_<k>.png         disparity of frame k, KITTI 2015 uint16 256·d (0 invalid: sky)
    DIR/<sequence>/disp_1/frame_<k>.png         disparity at k + step of the point seen at k, on k's grid
    DIR/<sequence>/disparity_mask/frame_<k>.png uint8 codes of frame k's points in the right camera (0 valid)
    DIR/<sequence>/flow_backward/frame_<k>.exr  flow of pair k from k + step to k, channels u, v (NaN invalid)
    DIR/<sequence>/image_right/frame_<k>.png    8-bit RGB of the right camera, the frames of image/
    DIR/<sequence>/class_id/frame_<k>.png       uint16 `SemanticClass` of frame k (0 sky); DIR/classes.json
    DIR/<sequence>/points/frame_<k>.exr         camera point of frame k, channels X, Y, Z, metres (NaN sky)
    DIR/<sequence>/scene_flow/frame_<k>.exr     X' - X of pair k, channels X, Y, Z, metres (NaN invalid)
    DIR/<sequence>/depth_next/frame_<k>.exr     camera z of frame k + step, its own grid, channel Z (+inf sky)
    DIR/<sequence>/objects/frame_<k>.json       each object's id, name, class, poses and box (JSON lists)

preset "random" exports `count` pairs of `torchflow.scene.random_scenes.random_pair(seed, i, ...)`, the
scenes of `SyntheticDrivingDataset(preset="random")`, pair i as the sequence random-<seed>-<i> whose one
pair k is the scene's first frame.

Each frame is rendered once: the pairs to write are walked in frame order, and each run of consecutive
pairs goes through one `torchflow.truth.render_sequence`, so a frame's rasters and image serve both
pairs that touch it; the image of frame k is pair k's image1, and that of a frame that starts no pair
(the last `step` frames) the image2 of the pair that ends on it.
The files of pair k are written by a background thread while pair k + 1 renders, and frames of at least
`PREFETCH_PIXELS` have their images formed in another, a pair ahead of the ground truth
(`render_sequence(prefetch=True)`); torch's intra-op threads are halved meanwhile, so that the threads
share the cores. Pairs are numbered
globally over the chosen sequences (in `PAPER_SEQUENCES` order), and shard I/N of P pairs exports the
consecutive ones numbered floor(I·P/N) to floor((I + 1)·P/N) - 1, so that a shard too renders each of its
frames once (a frame at the border of two shards is rendered by both).

settings.json is written before any other file, and every later export into DIR (another shard, a
resume, more sequences) must have the same settings or is refused, so that one folder never mixes
sizes. Every file is written atomically (`torchflow.io.atomic`), so a file under its final name is
complete and `resume` can skip it; a temporary file left by a killed export is removed by the next
export that writes the same file. The manifest is written last and merges with the one already in DIR.
Shards may run at once: settings.json, camera.json and the manifest are written under a lock
(DIR/.export.lock, removed when released).
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import threading
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from torchflow.data.export_outputs import (
    CLASS_TABLE_JSON,
    CLASSES,
    EXTRA_OUTPUTS,
    RENDERED,
    check_baseline,
    parse_outputs,
    to_uint8,
    write_added,
)
from torchflow.errors import UserError
from torchflow.io import write_exr_depth, write_exr_flow, write_flo, write_kitti_flow, write_png
from torchflow.io.atomic import TEMPORARY_MARK, temporary_target, write_bytes_atomic
from torchflow.progress import progress
from torchflow.scene.presets import PAPER_SEQUENCES, paper_sequence
from torchflow.scene.random_scenes import RandomRanges, random_pair
from torchflow.truth import render_sequence

FLOW_FORMATS = {"png": "flow_viz", "flo": "flow", "kitti": "flow_kitti", "exr": "flow_exr"}
"""--formats name -> the kind (and folder) of the flow file it writes."""
SUFFIX = {
    "image": ".png",
    "flow": ".flo",
    "flow_kitti": ".png",
    "flow_exr": ".exr",
    "flow_viz": ".png",
    "depth": ".exr",
    "mask": ".png",
    "object_id": ".png",
    "disp_0": ".png",
    "disp_1": ".png",
    "disparity_mask": ".png",
    "flow_backward": ".exr",
    "image_right": ".png",
    "class_id": ".png",
    "points": ".exr",
    "scene_flow": ".exr",
    "depth_next": ".exr",
    "objects": ".json",
}
"""Kind of a per-frame file -> its extension; the kind is also the folder name."""
MANIFEST = "manifest.json"
MANIFEST_VERSION = 1
SETTINGS = "settings.json"
SETTINGS_KEYS = ("preset", "width", "height", "supersample", "step", "baseline", "seed")
"""What every file of one export folder shares; a later export into the folder must match them all."""
SETTINGS_DEFAULTS = {"step": 1, "baseline": None, "seed": None}
"""The value of a setting that a folder exported before the setting was recorded was made with."""
LOCK = ".export.lock"
PREFETCH_PIXELS = 120_000
"""Frames of at least this many pixels have their images formed a pair ahead in a second thread. On
smaller ones Python's global lock, which both threads hold between torch's operations, costs more than
the second core gives: exporting S4T1 (two threads, best of three) took 0.42 s against 0.28 s in one at
64×48, 0.60 against 0.58 s at 320×240, 0.94 against 1.02 s at 480×360, 1.20 against 1.40 s at 640×480."""


@dataclass(frozen=True)
class _File:
    """One planned file: `kind` of `frame` of `sequence` (frame None for camera.json)."""

    sequence: str
    kind: str
    frame: int | None

    @property
    def relpath(self) -> str:
        if self.kind == "camera":
            return f"{self.sequence}/camera.json"
        return f"{self.sequence}/{self.kind}/frame_{self.frame:04d}{SUFFIX[self.kind]}"

    def entry(self) -> dict:
        return {"path": self.relpath, "sequence": self.sequence, "frame": self.frame, "kind": self.kind}


def parse_shard(text: str) -> tuple[int, int]:
    """ "I/N" -> (I, N) with 0 <= I < N, or a `ValueError` naming the mistake."""
    parts = text.split("/")
    try:
        index, count = (int(p) for p in parts)
    except ValueError:
        raise UserError(f"--shard {text}: expected I/N such as 0/4 (shard I of N, counted from 0)") from None
    if count < 1 or not 0 <= index < count:
        raise UserError(f"--shard {text}: need N >= 1 and 0 <= I < N, e.g. 0/{max(count, 2)}")
    return index, count


def parse_sequences(names: Sequence[str] | None) -> list[str]:
    """The chosen paper sequences, deduplicated, in `PAPER_SEQUENCES` order (all of them for None)."""
    if names is None:
        return list(PAPER_SEQUENCES)
    unknown = [n for n in names if n not in PAPER_SEQUENCES]
    if unknown:
        raise UserError(
            f"unknown --sequences {','.join(unknown)}; choose paper sequences such as S1T1 or complex-S4T4"
        )
    if not names:
        raise UserError("--sequences is empty; give comma-separated names such as S1T1,S4T1")
    return [n for n in PAPER_SEQUENCES if n in set(names)]


def parse_formats(names: Sequence[str]) -> list[str]:
    """Flow formats, deduplicated, in `FLOW_FORMATS` order, or a `ValueError` naming the unknown ones."""
    unknown = [n for n in names if n not in FLOW_FORMATS]
    if unknown:
        raise UserError(f"unknown --formats {','.join(unknown)}; choose from {','.join(FLOW_FORMATS)}")
    if not names:
        raise UserError(f"--formats is empty; choose from {','.join(FLOW_FORMATS)}")
    return [n for n in FLOW_FORMATS if n in set(names)]


def export(
    out: str | os.PathLike,
    sequences: Sequence[str] | None = None,
    *,
    formats: Sequence[str] = tuple(FLOW_FORMATS),
    size: tuple[int, int] = (480, 640),
    shard: tuple[int, int] = (0, 1),
    resume: bool = False,
    supersample: int = 2,
    step: int = 1,
    outputs: Sequence[str] = (),
    baseline: float | None = None,
    preset: str = "paper",
    count: int | None = None,
    seed: int = 0,
    device=None,
    progress: bool = True,
) -> dict:
    """Render and write the chosen paper sequences to `out` (layout in the module docstring).

    Args:
        out: the folder (created).
        sequences: preset "paper" only: names from `PAPER_SEQUENCES` (default all 32).
        formats: flow formats from `FLOW_FORMATS` (images, depth, mask, ids and camera are always written).
        size: (height, width) in pixels.
        shard: (I, N): export only the I-th of N equal runs of consecutive pairs (module docstring).
        resume: skip files that already exist (complete, thanks to atomic writes); render the pairs that
            miss any file and write only the missing ones.
        supersample: image supersampling factor passed to `render_sequence` (1, 2 or 4).
        step: pair k is frames (k, k + step), its flow, mask and the rest from frame k to k + step
            directly (`torchflow.truth.render_pair`); an int >= 1 below the frames of every sequence.
        outputs: names from `export_outputs.EXTRA_OUTPUTS`, files added to every pair (module docstring;
            default none).
        baseline: None (a mono camera) or the stereo baseline in metres, which the outputs of
            `export_outputs.STEREO_EXPORTS` need; recorded in settings.json.
        preset: "paper" (the sequences) or "random" (`count` pairs of the dataset's random scenes).
        count: preset "random" only: the number of pairs, an int >= 1.
        seed: preset "random" only: the dataset seed, an int in [0, 2**31); recorded in settings.json.
        device: where to render.
        progress: a progress bar (tqdm) or progress lines on stderr.

    Returns:
        {"pairs": pairs in this shard, "rendered": pairs rendered, "written": files written,
         "skipped": files skipped, "removed": stale temporary files removed, "manifest": its path}.

    Raises:
        UserError: an unknown sequence, format or output, a bad size, shard, supersample, step, baseline,
            preset, count or seed, a stereo output without a baseline; `out` holds an
            export with other settings (the message names each differing setting with both values); its
            settings.json or manifest.json cannot be read.

    Example:
        >>> export("out/paper", ["S4T1"], size=(48, 64), supersample=1)  # doctest: +SKIP
    """
    formats = parse_formats(formats)
    outputs = parse_outputs(outputs)
    check_baseline(baseline, outputs)
    index, count_of_shards = shard
    if count_of_shards < 1 or not 0 <= index < count_of_shards:
        raise UserError(f"shard must be (I, N) with 0 <= I < N, got {shard!r}")
    if supersample not in (1, 2, 4):
        raise UserError(f"supersample must be 1, 2 or 4, got {supersample!r}")
    height, width = _check_size(size)
    settings = {"preset": preset, "width": width, "height": height, "supersample": supersample, "step": step}
    if baseline is not None:
        settings["baseline"] = float(baseline)
    if preset == "paper":
        if count is not None or seed != 0:
            raise UserError("count and seed apply only to preset 'random'")
        names = parse_sequences(sequences)
        scenes = {name: paper_sequence(name, size=(height, width), baseline=baseline) for name in names}
        _check_step(step, scenes)
        jobs = [(name, k) for name in names for k in range(scenes[name].num_frames - step)]
    elif preset == "random":
        scenes, jobs = _random_scenes(sequences, count, seed, (height, width), step, baseline)
        settings["seed"] = seed
    else:
        raise UserError(f"preset must be 'paper' or 'random', got {preset!r}")
    plan, started = [], set()
    # shard I holds the I-th of N runs of consecutive pairs, so that its frames are rendered once each
    first, end = index * len(jobs) // count_of_shards, (index + 1) * len(jobs) // count_of_shards
    for name, k in jobs[first:end]:
        files = _pair_files(name, k, scenes[name].num_frames, formats, step, outputs)
        if name not in started:  # camera.json comes with the sequence's first pair in this shard
            started.add(name)
            files.insert(0, _File(name, "camera", None))
        plan.append((name, k, files))
    planned = [file for _, _, files in plan for file in files]

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with _locked(out):  # before any other file: a resume with other settings is refused, not mixed in
        _claim(out, settings)
        # this shard's files are written by no other shard, the shared ones only under this lock: any
        # temporary file of theirs found now was left by a killed export
        removed = _remove_temporaries(out, {f.relpath for f in planned} | {SETTINGS, MANIFEST, CLASSES})
        if "class_id" in outputs:
            write_bytes_atomic(out / CLASSES, CLASS_TABLE_JSON)

    stats = {"pairs": len(plan), "rendered": 0, "written": 0, "skipped": 0, "removed": removed}
    work = []  # (sequence, k, files, the files still to write, the outputs they need) per planned pair
    for name, k, files in plan:
        todo = [f for f in files if not (resume and (out / f.relpath).is_file())]
        work.append((name, k, files, todo, _outputs(k, todo, step)))
    bar = _progress(len(plan), progress)
    with _writing() as write, _shared_cores():
        for run in _runs(work):
            name = run[0][0]
            # a run asks for what any of its pairs needs: each output is what render_pair gives for it
            # alone (the flow always comes with its mask), and a frame's image is made once for both pairs
            wanted = sorted(set().union(*(outputs for *_, outputs in run)))
            frames = [k for _, k, *_, outputs in run if outputs]
            options = dict(outputs=wanted, supersample=supersample, device=device, step=step,
                           prefetch=prefetches((height, width)))  # fmt: skip
            pairs = render_sequence(scenes[name], frames, **options) if frames else _no_pairs()
            # closed here, also on an error: its image thread ends before the threads are restored
            with contextlib.closing(pairs):
                for _, k, files, todo, outputs in run:
                    bar.set_postfix_str(f"{name} pair {k}")
                    stats["skipped"] += len(files) - len(todo)
                    if todo:
                        pair = next(pairs)[1] if outputs else {}
                        write(functools.partial(_write_pair, out, scenes[name], k, deque(todo), pair))
                        stats["written"] += len(todo)
                        stats["rendered"] += any(f.kind != "camera" for f in todo)
                    bar.update(1)
    bar.close()
    stats["manifest"] = str(_write_manifest(out, settings, planned, scenes))
    return stats


def _random_scenes(sequences, count, seed, size: tuple[int, int], step, baseline) -> tuple[dict, list]:
    """The scenes (random-<seed>-<i>: scene) and jobs (name, first frame) of preset "random"."""
    if sequences is not None:
        raise UserError("sequences applies only to preset 'paper'; preset 'random' takes count and seed")
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise UserError(f"preset 'random' needs count, an int >= 1 (the number of pairs), got {count!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**31:
        raise UserError(f"seed must be an int in [0, 2**31), got {seed!r}")
    if isinstance(step, bool) or not isinstance(step, int) or step < 1:
        raise UserError(f"step must be an int >= 1 (pair k is frames k, k + step), got {step!r}")
    scenes, jobs = {}, []
    for i in range(count):
        scene, frame, _ = random_pair(seed, i, RandomRanges(), size, frames=step + 1, baseline=baseline)
        scenes[scene.name] = scene
        jobs.append((scene.name, frame))
    return scenes, jobs


def _check_size(size) -> tuple[int, int]:
    """(height, width) as two ints >= 1, or a UserError naming `size`."""
    try:
        height, width = size
    except (TypeError, ValueError):
        raise UserError(f"size must be (height, width) in pixels, got {size!r}") from None
    if not all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in (height, width)):
        raise UserError(f"size must be (height, width), two ints >= 1, got {size!r}")
    return height, width


def _check_step(step, scenes: dict) -> None:
    """`step`: an int >= 1 that leaves at least one pair in every sequence, or a UserError naming it."""
    if isinstance(step, bool) or not isinstance(step, int) or step < 1:
        raise UserError(f"step must be an int >= 1 (pair k is frames k, k + step), got {step!r}")
    shortest = min(scene.num_frames for scene in scenes.values())
    if step > shortest - 1:
        short = [name for name, scene in scenes.items() if scene.num_frames <= step]
        raise UserError(
            f"step {step} passes the last frame of sequences {short} ({shortest} frames); choose "
            f"step <= {shortest - 1}"
        )


def _pair_files(
    name: str, k: int, num_frames: int, formats: Sequence[str], step: int = 1, outputs: Sequence[str] = ()
) -> list[_File]:
    """Files of pair k: image k (and k + step where that frame starts no pair), flow in each format,
    depth, mask, ids, then the added `outputs` (right images for the same frames as the left)."""
    last = k + step > num_frames - 1 - step
    files = [_File(name, "image", k)]
    if last:
        files.append(_File(name, "image", k + step))
    files += [_File(name, FLOW_FORMATS[f], k) for f in formats]
    files += [_File(name, kind, k) for kind in ("depth", "mask", "object_id")]
    for output in outputs:
        kind = EXTRA_OUTPUTS[output]
        files.append(_File(name, kind, k))
        if kind == "image_right" and last:
            files.append(_File(name, kind, k + step))
    return files


def _runs(work: list) -> Iterator[list]:
    """The planned pairs in runs that one `render_sequence` serves: consecutive pairs of one sequence
    that both render something; a pair that renders nothing (only camera.json, or skipped) is a run of
    its own."""
    run: list = []
    for item in work:
        name, k, *_, outputs = item
        if run and not (outputs and run[-1][-1] and run[-1][:2] == (name, k - 1)):
            yield run
            run = []
        run.append(item)
    if run:
        yield run


def _outputs(k: int, todo: list[_File], step: int = 1) -> set[str]:
    """The `render_pair` outputs that the files `todo` of pair k (frames k, k + step) need (empty:
    nothing to render)."""
    kinds = {f.kind for f in todo}
    outputs = set()
    if kinds & {"flow", "flow_kitti", "flow_exr", "flow_viz", "mask"}:
        outputs |= {"flow", "mask", "valid"}  # always with the mask: flow alone skips the occlusion test
    if "depth" in kinds:
        outputs.add("depth")
    if "object_id" in kinds:
        outputs.add("object_id")
    for kind in kinds & set(RENDERED):
        outputs |= RENDERED[kind]
    for kind, first, second in (
        ("image", "image1", "image2"),
        ("image_right", "image_right1", "image_right2"),
    ):
        frames = {f.frame for f in todo if f.kind == kind}
        if k in frames:
            outputs.add(first)
        if k + step in frames:
            outputs.add(second)
    return outputs


def prefetches(size: tuple[int, int]) -> bool:
    """Whether the export forms the images of frames of `size` (H, W) in a second thread: frames of at
    least `PREFETCH_PIXELS`."""
    return size[0] * size[1] >= PREFETCH_PIXELS


@contextlib.contextmanager
def _writing() -> Iterator[Callable]:
    """A function that hands the writing of a pair (a job given a stop event) to one background thread,
    so that the files of pair k are encoded and written while pair k + 1 renders.

    One job at a time: handing over the next first waits for the one before and raises its error, so
    pairs are written in plan order and the first failure ends the export. Leaving, the calling thread
    runs the last job too, beside the writer (a job takes its files one at a time, so two threads share
    them), and waits for it; leaving on an error (Ctrl-C included) sets the stop event, and the job in
    flight stops after the file it is writing (complete, the writes being atomic).
    """
    stop = threading.Event()
    pending: Future | None = None
    last: Callable | None = None

    def write(job: Callable) -> None:
        nonlocal pending, last
        if pending is not None:
            pending.result()
        pending, last = pool.submit(job, stop), job

    with ThreadPoolExecutor(1, thread_name_prefix="torchflow-export") as pool:
        try:
            yield write
            if pending is not None:
                last(stop)  # nothing renders any more: the last pair's files are shared with the writer
                pending.result()
        except BaseException:
            stop.set()
            raise


@contextlib.contextmanager
def _shared_cores() -> Iterator[None]:
    """Torch's intra-op threads halved while the export runs: its rendering thread and, on frames of at
    least `PREFETCH_PIXELS`, the one that forms the images (`render_sequence(prefetch=True)`) each take
    half the cores, and the writer the time they leave; with all the cores each they would oversubscribe
    them. `torch.set_num_threads` is the process's: other threads rendering meanwhile get half too."""
    threads = torch.get_num_threads()
    torch.set_num_threads(max(1, threads // 2))
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def _no_pairs() -> Iterator[tuple[int, dict]]:
    """The pairs of a run that renders nothing."""
    yield from ()


def _write_pair(out: Path, scene, k: int, todo: deque, pair: dict, stop: threading.Event) -> None:
    """Write the files `todo` of pair k from its rendered `pair`, taking them from the left one at a
    time (so that several threads may share them), until none is left or `stop` is set."""
    while not stop.is_set():
        try:
            file = todo.popleft()
        except IndexError:
            return
        path = out / file.relpath
        path.parent.mkdir(parents=True, exist_ok=True)
        # every shard with a pair of the sequence writes its camera.json: one at a time
        with _locked(out) if file.kind == "camera" else contextlib.nullcontext():
            _write_file(path, file, k, pair, scene)


def _write_file(path: Path, file: _File, k: int, pair: dict, scene) -> None:
    """Write one file of pair k from the rendered `pair`."""
    kind = file.kind
    if kind == "camera":
        write_bytes_atomic(path, _camera_json(scene))
    elif kind == "image":
        write_png(path, to_uint8(pair["image1" if file.frame == k else "image2"]))
    elif kind == "flow":
        write_flo(path, pair["flow"])
    elif kind == "flow_kitti":
        write_kitti_flow(path, pair["flow"], pair["valid"])
    elif kind == "flow_exr":
        write_exr_flow(path, pair["flow"])
    elif kind == "flow_viz":
        from torchflow.viz import flow_to_color

        write_png(path, flow_to_color(pair["flow"], valid=pair["valid"]).permute(1, 2, 0).cpu().numpy())
    elif kind == "depth":
        write_exr_depth(path, pair["depth"])
    elif kind == "mask":
        write_png(path, pair["mask"].cpu().numpy().astype(np.uint8))
    elif kind == "object_id":
        write_png(path, (pair["object_id"] + 1).cpu().numpy().astype(np.uint16))
    else:
        write_added(path, kind, file.frame == k, pair)


def _camera_json(scene) -> bytes:
    """camera.json: intrinsics K (3×3), width, height, fps, and world_T_camera (4×4) of every frame."""
    intrinsics = scene.intrinsics
    camera = {
        "sequence": scene.name,
        "width": intrinsics.width,
        "height": intrinsics.height,
        "fps": scene.fps,
        "K": intrinsics.K.tolist(),
        "frames": scene.num_frames,
        "world_T_camera": [scene.camera_pose(k).tolist() for k in range(scene.num_frames)],
    }
    return (json.dumps(camera, indent=1) + "\n").encode()


def _read_json(path: Path, fix: str) -> dict:
    """The JSON object in `path`, or a UserError naming the file, what is wrong and `fix`."""
    try:
        data = json.loads(path.read_bytes())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise UserError(f"{path}: not valid JSON ({error}); {fix}") from None
    if not isinstance(data, dict):
        raise UserError(f"{path}: expected a JSON object, found {type(data).__name__}; {fix}")
    return data


def _read_manifest(out: Path) -> dict | None:
    """DIR/manifest.json (None if there is none), checked to hold "files" (each with a "path") and
    "sequences"; a UserError naming the file otherwise."""
    path = out / MANIFEST
    if not path.is_file():
        return None
    fix = "delete it and run the same export with --resume to write it again"
    manifest = _read_json(path, fix)
    files, sequences = manifest.get("files"), manifest.get("sequences")
    if not (
        isinstance(files, list)
        and all(isinstance(entry, dict) and isinstance(entry.get("path"), str) for entry in files)
        and isinstance(sequences, dict)
    ):
        raise UserError(f"{path}: not a torchflow export manifest (no list of files with paths); {fix}")
    return manifest


def _refuse_other_settings(out: Path, source: str, recorded: dict, settings: dict) -> None:
    """A UserError naming every setting in which `recorded` (read from `source`) and `settings` differ."""

    def value(values, key):
        return values.get(key, SETTINGS_DEFAULTS.get(key))

    differ = [key for key in SETTINGS_KEYS if value(recorded, key) != value(settings, key)]
    if differ:
        was = ", ".join(f"{key}={value(recorded, key)!r}" for key in differ)
        now = ", ".join(f"{key}={value(settings, key)!r}" for key in differ)
        raise UserError(
            f"--out {out}: its {source} has {was}, this export {now}; "
            "use another --out, or the recorded settings to add to this one"
        )


def _claim(out: Path, settings: dict) -> None:
    """Check `settings` against DIR/settings.json and DIR/manifest.json; write settings.json if missing.

    Called under the lock and before any other file is written, so that an export interrupted before
    its manifest still records what its files were made with.
    """
    path = out / SETTINGS
    if path.is_file():
        fix = f"it records how the files in {out} were made: restore it, or use another --out"
        recorded = _read_json(path, fix)
        _refuse_other_settings(out, SETTINGS, recorded, settings)
    manifest = _read_manifest(out)
    if manifest is not None:  # also covers folders exported before settings.json was written
        _refuse_other_settings(out, MANIFEST, manifest, settings)
    if not path.is_file():
        write_bytes_atomic(path, (json.dumps(settings, indent=1) + "\n").encode())


def _remove_temporaries(out: Path, relpaths: set[str]) -> int:
    """Remove torchflow's temporary files (`torchflow.io.atomic`) under `out` whose final path is in
    `relpaths`; return how many were removed. Any other file, dot-file or not, stays."""
    removed = 0
    for path in out.rglob(f".*{TEMPORARY_MARK}*.tmp"):
        target = temporary_target(path)
        if target is not None and target.relative_to(out).as_posix() in relpaths and path.is_file():
            path.unlink(missing_ok=True)
            removed += 1
    return removed


def _write_manifest(out: Path, settings: dict, planned: list[_File], scenes: dict) -> Path:
    """Merge this run's files into DIR/manifest.json (by path, sorted) and write it atomically."""
    path = out / MANIFEST
    with _locked(out):
        old = _read_manifest(out)
        if old is not None:
            _refuse_other_settings(out, MANIFEST, old, settings)
        old = old or {"files": [], "sequences": {}}
        files = {entry["path"]: entry for entry in old["files"]}
        files.update((f.relpath, f.entry()) for f in planned)
        sequences = dict(old["sequences"])
        sequences.update({f.sequence: {"frames": scenes[f.sequence].num_frames} for f in planned})
        manifest = {
            "version": MANIFEST_VERSION,
            **settings,
            "sequences": {name: sequences[name] for name in sorted(sequences, key=_sequence_order)},
            "files": [files[key] for key in sorted(files)],
        }
        write_bytes_atomic(path, (json.dumps(manifest, indent=1) + "\n").encode())
    return path


def _sequence_order(name: str) -> tuple:
    """Paper sequences in `PAPER_SEQUENCES` order, then random-<seed>-<i> by seed and i."""
    if name in PAPER_SEQUENCES:
        return (0, PAPER_SEQUENCES.index(name))
    return (1, *(int(part) if part.isdigit() else 0 for part in name.split("-")[1:]), name)


@contextlib.contextmanager
def _locked(out: Path) -> Iterator[None]:
    """An exclusive advisory lock (POSIX flock) on DIR/.export.lock, so that shards running at once take
    turns at the shared files; the lock file is removed on release, so a finished export leaves none.

    A waiter may have opened the file that the holder then removes: after taking the lock it checks
    that its file is still the one at that path, and starts again on a fresh one if not.
    """
    try:
        import fcntl
    except ImportError:  # no flock on Windows: shards there should not start or finish at the same moment
        yield
        return
    path = out / LOCK
    while True:
        handle = open(path, "a")
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            if os.path.samestat(os.fstat(handle.fileno()), os.stat(path)):
                break
        except FileNotFoundError:
            pass
        handle.close()
    try:
        yield
    finally:
        path.unlink(missing_ok=True)  # still held: whoever opened this file now finds it gone
        handle.close()


_progress = functools.partial(progress, desc="export", unit="pair")
