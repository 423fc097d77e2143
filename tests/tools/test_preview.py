"""`torchflow preview`: the frames it encodes (panels side by side, one flow scale for the whole video),
the video decoded back (count, size, panels within codec error, fps), the scenes it names, atomic
writes and its errors."""

import sys

import numpy as np
import pytest
import torch

from torchflow.errors import UserError
from torchflow.scene.classes import CLASS_COLOURS
from torchflow.scene.presets import paper_sequence
from torchflow.scene.random_scenes import RandomRanges, random_pair
from torchflow.tools.cli import main
from torchflow.tools.preview import preview_frames, preview_scene, write_preview, write_video
from torchflow.truth.pair import render_pair
from torchflow.viz import flow_to_color

try:
    import imageio.v3 as iio
    import imageio_ffmpeg  # noqa: F401
except ImportError:
    iio = None
needs_ffmpeg = pytest.mark.skipif(
    iio is None, reason="imageio-ffmpeg is not installed (the video extra: pip install 'torchflow[video]')"
)

SIZE = (48, 64)
PAIRS = 3


@pytest.fixture(scope="module")
def scene():
    return paper_sequence("complex-S4T4", size=SIZE)


@pytest.fixture(scope="module")
def reference(scene):
    """Per pair: the image, flow, valid and class map of render_pair, and the largest valid magnitude."""
    pairs = [render_pair(scene, k, outputs=("image1", "flow", "valid", "class_id")) for k in range(PAIRS)]
    largest = max(float(p["flow"][:, p["valid"]].double().norm(dim=0).max()) for p in pairs)
    return pairs, largest


def _panels(pair, max_flow):
    image = (pair["image1"].clamp(0, 1) * 255).round().to(torch.uint8).permute(1, 2, 0).numpy()
    flow = flow_to_color(pair["flow"], max_flow=max_flow, valid=pair["valid"]).permute(1, 2, 0).numpy()
    colours = np.zeros((max(CLASS_COLOURS) + 1, 3), np.uint8)
    for cls, rgb in CLASS_COLOURS.items():
        colours[int(cls)] = rgb
    return image, flow, colours[pair["class_id"].numpy()]


class TestPreviewFrames:
    def test_panels_side_by_side_at_one_scale(self, scene, reference):
        pairs, largest = reference
        frames = list(preview_frames(scene, range(PAIRS), largest, ("image", "flow", "class")))
        assert len(frames) == PAIRS
        for frame, pair in zip(frames, pairs, strict=True):
            assert frame.shape == (SIZE[0], 3 * SIZE[1], 3) and frame.dtype == np.uint8
            assert np.array_equal(frame, np.concatenate(_panels(pair, largest), axis=1))

    def test_the_scale_is_the_largest_valid_flow_of_all_pairs(self, scene, reference, tmp_path):
        pairs, largest = reference
        per_pair = [float(p["flow"][:, p["valid"]].double().norm(dim=0).max()) for p in pairs]
        assert max(per_pair) - min(per_pair) > 1e-3  # the pairs' own scales differ: one scale matters
        if iio is None:
            pytest.skip("imageio-ffmpeg is not installed (the video extra)")
        result = write_preview(scene, tmp_path / "x.mp4", pairs=PAIRS, panels=("flow",))
        assert result["max_flow"] == pytest.approx(largest, rel=1e-6)

    def test_panels_in_the_order_given(self, scene, reference):
        pairs, largest = reference
        frame = next(preview_frames(scene, [0], largest, ("class", "image")))
        image, _, classes = _panels(pairs[0], largest)
        assert np.array_equal(frame, np.concatenate((classes, image), axis=1))


@needs_ffmpeg
class TestVideo:
    def test_mp4_decodes_back(self, scene, reference, tmp_path):
        pairs, largest = reference
        path = tmp_path / "preview.mp4"
        result = write_preview(scene, path, pairs=PAIRS, panels=("image", "flow", "class"))
        assert result["frames"] == PAIRS and (result["height"], result["width"]) == (SIZE[0], 3 * SIZE[1])
        video = iio.imread(path, plugin="FFMPEG")
        assert video.shape == (PAIRS, SIZE[0], 3 * SIZE[1], 3)
        meta = iio.immeta(path, plugin="FFMPEG")
        assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p") and meta["fps"] == 24.0
        for frame, pair in zip(video, pairs, strict=True):
            for p, panel in enumerate(_panels(pair, largest)):
                decoded = frame[:, p * SIZE[1] : (p + 1) * SIZE[1]].astype(float)
                # H.264 at crf 18 and 4:2:0 chroma: a few levels on average, more at colour edges
                assert np.abs(decoded - panel).mean() < 6, p
        assert list(tmp_path.iterdir()) == [path]  # no temporary file left

    def test_fps_and_odd_sizes(self, tmp_path):
        scene = paper_sequence("S4T4", size=(45, 63))
        path = tmp_path / "odd.mp4"
        result = write_preview(scene, path, pairs=2, fps=10, panels=("image",))
        assert (result["height"], result["width"]) == (46, 64)  # one black row and column more
        video = iio.imread(path, plugin="FFMPEG")
        assert video.shape == (2, 46, 64, 3) and iio.immeta(path, plugin="FFMPEG")["fps"] == 10.0
        assert video[:, 45].max() < 24 and video[:, :, 63].max() < 24

    def test_gif(self, scene, tmp_path):
        path = tmp_path / "preview.gif"
        write_preview(scene, path, pairs=2)
        frames = iio.imread(path, plugin="pillow")
        assert frames.shape[:3] == (2, SIZE[0], 2 * SIZE[1])

    def test_a_failed_write_leaves_nothing(self, tmp_path):
        def frames():
            yield np.zeros((8, 8, 3), np.uint8)
            raise RuntimeError("render failed")

        with pytest.raises(RuntimeError, match="render failed"):
            write_video(tmp_path / "x.mp4", frames(), fps=24)
        assert list(tmp_path.iterdir()) == []

    def test_cli(self, tmp_path, capsys):
        path = tmp_path / "r.mp4"
        assert main(["preview", "complex-S4T4", "--out", str(path), "--frames", "2", "--size", "64x48",
                     "--panels", "flow,class", "--max-flow", "5", "--no-progress"]) == 0  # fmt: skip
        printed = capsys.readouterr().out
        assert "2 frames of complex-S4T4" in printed and "one scale for the whole video" in printed
        assert "full saturation at 5.00 px" in printed
        assert iio.imread(path, plugin="FFMPEG").shape == (2, 48, 128, 3)


class TestPreviewScene:
    def test_paper_sequence(self):
        scene, first, pairs = preview_scene("S2T3", size=SIZE)
        assert (scene.name, first, pairs) == ("S2T3", 0, scene.num_frames - 1)
        assert scene.intrinsics.size == SIZE

    def test_random_clip(self):
        scene, first, pairs = preview_scene("random:3:2", size=SIZE, pairs=5)
        expected, frame, _ = random_pair(3, 2, RandomRanges(), SIZE, frames=6)
        assert (scene.name, first, pairs) == (expected.name, frame, 5)
        assert scene.num_frames == frame + 6
        assert preview_scene("random:3", size=SIZE)[0].name == "random-3-0"

    def test_scene_file_rescaled(self):
        scene, first, _ = preview_scene("scenes/urban.toml", size=SIZE)
        assert first == 0 and scene.intrinsics.size == SIZE

    def test_errors(self):
        with pytest.raises(UserError, match="scene 'S9T9' is not a paper sequence"):
            preview_scene("S9T9")
        with pytest.raises(UserError, match="pairs 99: scene 'S4T4' has 9 pairs"):
            preview_scene("S4T4", pairs=99)
        with pytest.raises(FileNotFoundError):
            preview_scene("missing.toml")


class TestErrors:
    def test_extension(self, scene, tmp_path):
        with pytest.raises(UserError, match=r"path .*x\.avi: a preview is an \.mp4 \(H\.264\) or a \.gif"):
            write_preview(scene, tmp_path / "x.avi")

    def test_cli_names_out(self, tmp_path, capsys):
        assert main(["preview", "S1T1", "--out", str(tmp_path / "x.avi")]) == 2
        assert "--out" in capsys.readouterr().err

    def test_cli_unknown_scene(self, tmp_path, capsys):
        assert main(["preview", "S9T9", "--out", str(tmp_path / "x.mp4")]) == 2
        assert "SCENE: scene 'S9T9'" in capsys.readouterr().err

    def test_missing_ffmpeg_says_what_to_install(self, scene, tmp_path, monkeypatch):
        monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import raises ImportError
        with pytest.raises(UserError, match=r"pip install 'torchflow\[video\]'"):
            write_preview(scene, tmp_path / "x.mp4")

    def test_pairs_and_panels(self, scene, tmp_path):
        if iio is None:
            pytest.skip("imageio-ffmpeg is not installed (the video extra)")
        with pytest.raises(UserError, match="pairs must be an int in"):
            write_preview(scene, tmp_path / "x.mp4", pairs=scene.num_frames)
        with pytest.raises(UserError, match="panels"):
            write_preview(scene, tmp_path / "x.mp4", panels=("image", "depth"))
        with pytest.raises(UserError, match="fps must be a positive number, got 0"):
            write_preview(scene, tmp_path / "x.mp4", fps=0)
        with pytest.raises(UserError, match="first must be a frame in"):
            write_preview(scene, tmp_path / "x.mp4", first=scene.num_frames - 1)
        assert list(tmp_path.iterdir()) == []
