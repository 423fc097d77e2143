"""Writing an export's files: one background thread writes pair k's files while pair k + 1 renders.

Encoding a pair's files costs about as much CPU as a third of rendering it (zlib for the PNGs, EXR
compression), so the renderer hands each pair to a writer thread and goes on with the next.
"""

from __future__ import annotations

import contextlib
import json
import threading
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

from torchflow.data.export_folder import locked
from torchflow.data.export_outputs import FOLDERS
from torchflow.data.export_plan import ExportFile
from torchflow.io.atomic import write_bytes_atomic
from torchflow.scene.scene import Scene

__all__ = ["camera_json", "write_file", "write_pair", "writing"]


@contextlib.contextmanager
def writing() -> Iterator[Callable]:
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


def write_pair(out: Path, scene: Scene, k: int, todo: deque, pair: dict, stop: threading.Event) -> None:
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
        with locked(out) if file.kind == "camera" else contextlib.nullcontext():
            write_file(path, file, k, pair, scene)


def write_file(path: Path, file: ExportFile, k: int, pair: dict, scene: Scene) -> None:
    """Write one file of pair k from the rendered `pair`."""
    if file.kind == "camera":
        write_bytes_atomic(path, camera_json(scene))
    else:
        FOLDERS[file.kind].write_file(path, pair, file.frame == k)


def camera_json(scene: Scene) -> bytes:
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
