"""`torchflow validate` through main(): frames saved by Pillow, flow packed by hand or by torchflow.io."""

from __future__ import annotations

import json
import re
import struct

import numpy as np
import pytest
import torch

from torchflow.io import write_exr_flow, write_kitti_flow
from torchflow.tools.cli import main

Image = pytest.importorskip("PIL.Image")

WIDTH, HEIGHT = 64, 48
SHIFT_U, SHIFT_V = 0.37, -0.62  # frame 2 is frame 1 moved by this much: flow (u, v) everywhere
# pixels (i, j) whose sample (i + u, j + v) lies in [0, W - 1] x [0, H - 1]: columns 0..62, rows 1..47
WARPED_PIXELS = 63 * 47
UNKNOWN_ROWS, UNKNOWN_COLS = slice(10, 20), slice(20, 30)  # a 10×10 block inside the warped region
LINE = re.compile(r"^NRMSE (\S+) over (\d+) pixels \(([\d.]+)% of 64x48 have a warp\); image1 .*, flow .*$")


def smooth_image(x: np.ndarray, y: np.ndarray, channels: int) -> np.ndarray:
    """(H, W, channels) in [0.1, 0.9]: a few fixed plane waves per channel, wavelengths 12 to 30 px."""
    rng = np.random.default_rng(7)
    planes = []
    for _ in range(channels):
        value = np.full(x.shape, 0.5)
        for _ in range(4):
            angle, wavelength, phase = rng.uniform(0, np.pi), rng.uniform(12, 30), rng.uniform(0, 2 * np.pi)
            k = 2 * np.pi / wavelength
            value += 0.1 * np.sin(k * np.cos(angle) * x + k * np.sin(angle) * y + phase)
        planes.append(value)
    return np.stack(planes, axis=-1)


def save_with_pillow(path, image: np.ndarray, mode: str) -> None:
    """Save an (H, W, C) float image in [0, 1] as PNG in Pillow `mode` (RGB, RGBA, L or I;16)."""
    if mode == "I;16":
        array = np.round(image[:, :, 0] * 65535).astype(np.uint16)
    else:
        array = np.round(image * 255).astype(np.uint8)
        if mode == "L":
            array = array[:, :, 0]
        elif mode == "RGBA":  # alpha that the command must drop
            array = np.concatenate((array, np.full((HEIGHT, WIDTH, 1), 77, np.uint8)), axis=2)
    picture = Image.fromarray(array)
    assert picture.mode == mode
    picture.save(path)


def write_pair(folder, mode: str = "RGB"):
    """Frame 1 f(x, y) and frame 2 f(x - u, y - v), computed analytically, as PNGs; returns their paths."""
    y, x = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float64)
    channels = 1 if mode in ("L", "I;16") else 3
    image1, image2 = folder / "frame1.png", folder / "frame2.png"
    save_with_pillow(image1, smooth_image(x, y, channels), mode)
    save_with_pillow(image2, smooth_image(x - SHIFT_U, y - SHIFT_V, channels), mode)
    return image1, image2


def write_flo_by_hand(path, u: np.ndarray, v: np.ndarray) -> None:
    """Middlebury layout by struct: float 202021.25, int32 width, height, then (u, v) float32 pairs."""
    header = struct.pack("<fii", 202021.25, u.shape[1], u.shape[0])
    path.write_bytes(header + np.stack((u, v), axis=-1).astype("<f4").tobytes())


def constant_flow(unknown_block: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, v, known) planes of the translation; with `unknown_block` a 10×10 block is unknown."""
    u, v = np.full((HEIGHT, WIDTH), SHIFT_U), np.full((HEIGHT, WIDTH), SHIFT_V)
    known = np.ones((HEIGHT, WIDTH), bool)
    if unknown_block:
        known[UNKNOWN_ROWS, UNKNOWN_COLS] = False
    return u, v, known


def run_validate(capsys, argv):
    """main(['validate', *argv]) -> (status, stdout, stderr)."""
    status = main(["validate", *map(str, argv)])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def parse(out: str) -> tuple[float, int, float]:
    """(nrmse, pixels, percentage) from the command's one line."""
    lines = out.splitlines()
    assert len(lines) == 1, out
    match = LINE.match(lines[0])
    assert match, lines[0]
    return float(match[1]), int(match[2]), float(match[3])


class TestValidateCommand:
    @pytest.mark.parametrize("mode", ["RGB", "RGBA", "L", "I;16"])
    def test_translation_pair(self, tmp_path, capsys, mode):
        image1, image2 = write_pair(tmp_path, mode)
        flow = tmp_path / "flow.flo"
        write_flo_by_hand(flow, *constant_flow()[:2])
        status, out, err = run_validate(capsys, [image1, image2, flow])
        assert (status, err) == (0, "")
        score, pixels, percentage = parse(out)
        assert score < 0.01
        assert pixels == WARPED_PIXELS
        assert percentage == pytest.approx(100 * WARPED_PIXELS / (WIDTH * HEIGHT), abs=0.05)
        assert str(image1) in out and str(image2) in out and str(flow) in out

    def test_wrong_flow_scores_worse(self, tmp_path, capsys):
        image1, image2 = write_pair(tmp_path)
        flow = tmp_path / "zero.flo"
        write_flo_by_hand(flow, np.zeros((HEIGHT, WIDTH)), np.zeros((HEIGHT, WIDTH)))
        score, pixels, _ = parse(run_validate(capsys, [image1, image2, flow])[1])
        assert score > 0.02  # about 10 times the score of the right flow
        assert pixels == WIDTH * HEIGHT

    def test_out_files(self, tmp_path, capsys):
        image1, image2 = write_pair(tmp_path)
        flow = tmp_path / "flow.flo"
        write_flo_by_hand(flow, *constant_flow()[:2])
        out_dir = tmp_path / "new" / "report"
        status, out, _ = run_validate(capsys, [image1, image2, flow, "--out", out_dir])
        assert status == 0
        score, pixels, _ = parse(out)
        for name, mode in (("warped.png", "RGB"), ("error.png", "L"), ("flow_color.png", "RGB")):
            with Image.open(out_dir / name) as picture:
                assert (picture.size, picture.mode) == ((WIDTH, HEIGHT), mode), name
        with Image.open(out_dir / "error.png") as picture:
            error = np.asarray(picture)
        assert error[0].max() == 0 and error[:, -1].max() == 0  # outside the mask: row 0, column 63
        assert np.percentile(error[1:, :-1], 99) == pytest.approx(255, abs=1)  # 99th percentile -> 255
        with Image.open(out_dir / "warped.png") as picture:
            warped = np.asarray(picture).astype(np.float64) / 255
        expected = np.asarray(Image.open(image1)).astype(np.float64) / 255
        assert np.abs(warped[1:, :-1] - expected[1:, :-1]).max() < 0.02
        metrics = json.loads((out_dir / "metrics.json").read_text())
        assert set(metrics) == {"nrmse", "pixels", "fraction", "image1", "image2", "flow"}
        assert metrics["nrmse"] == pytest.approx(score, abs=1e-6)
        assert metrics["pixels"] == pixels == WARPED_PIXELS
        assert metrics["fraction"] == pytest.approx(WARPED_PIXELS / (WIDTH * HEIGHT))
        assert (metrics["image1"], metrics["image2"], metrics["flow"]) == (
            str(image1),
            str(image2),
            str(flow),
        )
        assert not list(out_dir.glob(".*.tmp"))

    def test_flo_kitti_exr_agree(self, tmp_path, capsys):
        """One flow with a block of unknown pixels in three formats: same pixels, NRMSE within 1e-3."""
        image1, image2 = write_pair(tmp_path)
        u, v, known = constant_flow(unknown_block=True)
        flo, kitti, exr = tmp_path / "flow.flo", tmp_path / "flow.png", tmp_path / "flow.exr"
        write_flo_by_hand(flo, np.where(known, u, 1e10), np.where(known, v, 1e10))  # Middlebury unknown
        flow = torch.from_numpy(np.stack((u, v)))
        write_kitti_flow(kitti, flow, valid=torch.from_numpy(known))  # rounds to 1/64 px
        write_exr_flow(exr, torch.where(torch.from_numpy(known), flow, torch.nan))
        results = [parse(run_validate(capsys, [image1, image2, path])[1]) for path in (flo, kitti, exr)]
        unknown_pixels = known[UNKNOWN_ROWS, UNKNOWN_COLS].size
        for score, pixels, _ in results:
            assert pixels == WARPED_PIXELS - unknown_pixels
            assert score == pytest.approx(results[0][0], abs=1e-3)
            assert score < 0.01

    def test_help(self, capsys):
        with pytest.raises(SystemExit) as exit_info:
            main(["validate", "--help"])
        assert exit_info.value.code == 0
        out = capsys.readouterr().out
        assert "IMAGE1" in out and "FLOW" in out and "--out" in out


def _mistake(tmp_path, case: str) -> list:
    """Arguments of one user mistake, with its files made in tmp_path."""
    image1, image2 = write_pair(tmp_path)
    flow = tmp_path / "flow.flo"
    write_flo_by_hand(flow, *constant_flow()[:2])
    if case == "missing image":
        return [tmp_path / "absent.png", image2, flow]
    if case == "missing flow":
        return [image1, image2, tmp_path / "absent.flo"]
    if case == "unknown extension":
        (tmp_path / "flow.txt").write_bytes(flow.read_bytes())
        return [image1, image2, tmp_path / "flow.txt"]
    if case == "size mismatch":
        small = tmp_path / "small.png"
        Image.open(image2).crop((0, 0, WIDTH - 4, HEIGHT)).save(small)
        return [image1, small, flow]
    if case == "8-bit KITTI":
        kitti = tmp_path / "kitti8.png"
        Image.fromarray(np.zeros((HEIGHT, WIDTH, 3), np.uint8)).save(kitti)
        return [image1, image2, kitti]
    if case == "image not a PNG":
        return [flow, image2, flow]
    if case == "grey and colour":
        grey = tmp_path / "grey.png"
        Image.open(image2).convert("L").save(grey)
        return [image1, grey, flow]
    if case == "out is a file":
        return [image1, image2, flow, "--out", image1]
    if case == "out under a file":
        return [image1, image2, flow, "--out", tmp_path / "frame1.png" / "report"]
    if case == "nothing warps":
        unknown = tmp_path / "unknown.flo"
        write_flo_by_hand(unknown, np.full((HEIGHT, WIDTH), 1e10), np.full((HEIGHT, WIDTH), 1e10))
        return [image1, image2, unknown, "--out", tmp_path / "report"]
    if case == "no contrast":
        flat = tmp_path / "flat.png"
        Image.fromarray(np.full((HEIGHT, WIDTH, 3), 128, np.uint8)).save(flat)
        return [flat, image2, flow, "--out", tmp_path / "report"]
    if case == "flow leads outside":
        outside = tmp_path / "outside.flo"
        write_flo_by_hand(outside, np.full((HEIGHT, WIDTH), 2.0 * WIDTH), np.zeros((HEIGHT, WIDTH)))
        return [image1, image2, outside, "--out", tmp_path / "report"]
    raise AssertionError(case)


MISTAKES = {
    "missing image": "absent.png: no such file",
    "missing flow": "absent.flo: no such file",
    "unknown extension": "unknown extension '.txt'",
    "size mismatch": "small.png is 60x48 but FLOW",
    "8-bit KITTI": "kitti8.png: a KITTI flow PNG is 16-bit RGB, this one is 8-bit RGB",
    "image not a PNG": "flow.flo: not a PNG file",
    "grey and colour": "grey.png is grey",
    "out is a file": "exists and is not a folder",
    "out under a file": "frame1.png is a file, not a folder",
    "nothing warps": "unknown.flo: no pixel of IMAGE1 has a warp",
    "flow leads outside": "outside.flo: no pixel of IMAGE1 has a warp",
    "no contrast": "NRMSE is undefined: IMAGE1",
}


class TestValidateMistakes:
    @pytest.mark.parametrize("case", list(MISTAKES))
    def test_one_line_and_status_2(self, tmp_path, capsys, case):
        status, out, err = run_validate(capsys, _mistake(tmp_path, case))
        assert status == 2
        assert out == ""
        assert err.endswith("\n") and err.count("\n") == 1, err
        assert err.startswith("torchflow validate: error: ")
        assert MISTAKES[case] in err
        assert not (tmp_path / "report").exists()

    def test_no_contrast_says_why(self, tmp_path, capsys):
        """A flat frame t has no range to normalise by: NaN would be no answer, and status 0 a lie."""
        status, out, err = run_validate(capsys, _mistake(tmp_path, "no contrast"))
        assert status == 2 and out == "" and "nan" not in err.lower()
        assert f"has no contrast over the {WARPED_PIXELS} pixels with a warp" in err
        assert "largest value equals its smallest" in err
