from __future__ import annotations

import errno
import os
import struct
import zlib
from pathlib import Path

import cv2
import kornia_rs.io
import numpy as np
import pytest
from PIL import Image

from torchflow.io import read_png, write_png
from torchflow.io.png import DEFLATE_MAX_RATIO, MAX_DECODED_BYTES


def _chunk(tag: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)


def _png(width: int, height: int, bit_depth: int, colour_type: int, raw: bytes, extra: bytes = b"") -> bytes:
    """A PNG from its filtered scanlines `raw`, written here independently of the code under test."""
    header = struct.pack(">IIBBBBB", width, height, bit_depth, colour_type, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + _chunk(b"IHDR", header)
        + extra
        + _chunk(b"IDAT", zlib.compress(raw, 9))
        + _chunk(b"IEND", b"")
    )


def _scanlines(image: np.ndarray) -> bytes:
    """The unfiltered scanlines of an image: a filter-type byte 0, then the row's samples, big-endian."""
    rows = image.astype(">u2" if image.dtype == np.uint16 else np.uint8).reshape(image.shape[0], -1)
    return np.concatenate((np.zeros((image.shape[0], 1), np.uint8), rows.view(np.uint8)), axis=1).tobytes()


def _random_image(dtype, shape) -> np.ndarray:
    image = np.random.default_rng(0).integers(0, np.iinfo(dtype).max, shape, endpoint=True).astype(dtype)
    image.flat[0] = 0x12 if dtype == np.uint8 else 0x1234  # a 16-bit value whose two bytes differ
    return image


def _read_independently(path) -> np.ndarray:
    """Pillow where it keeps every bit (8-bit, 16-bit grey); OpenCV for 16-bit RGB(A), which Pillow cuts."""
    with Image.open(path) as image:
        if image.mode in ("L", "RGB", "RGBA", "I;16") and image.tile[0].args in ("L", "RGB", "RGBA", "I;16B"):
            return np.array(image)
    bgr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)  # H×W×C as B, G, R[, A]
    return bgr[:, :, [2, 1, 0, 3][: bgr.shape[2]]]


SHAPES = [(5, 7), (5, 7, 3), (5, 7, 4)]


class TestWritePng:
    @pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
    @pytest.mark.parametrize("shape", SHAPES)
    def test_read_back_by_pillow_or_opencv(self, tmp_path, dtype, shape):
        image = _random_image(dtype, shape)
        write_png(tmp_path / "a.png", image)
        read = _read_independently(tmp_path / "a.png")
        assert read.dtype == dtype and read.shape == shape
        np.testing.assert_array_equal(read, image)

    @pytest.mark.parametrize("shape", SHAPES)
    def test_16_bit_is_big_endian_on_disk(self, tmp_path, shape):
        write_png(tmp_path / "a.png", np.full(shape, 0x1234, np.uint16))
        assert _read_independently(tmp_path / "a.png").flat[0] == 0x1234

    def test_header_on_disk(self, tmp_path):
        write_png(tmp_path / "a.png", np.zeros((5, 7, 4), np.uint16))
        width, height, bit_depth, colour_type = struct.unpack(
            ">IIBB", (tmp_path / "a.png").read_bytes()[16:26]
        )
        assert (width, height, bit_depth, colour_type) == (7, 5, 16, 6)

    def test_strided_and_read_only_arrays(self, tmp_path):
        image = _random_image(np.uint8, (6, 14, 3))[:, ::2]
        image.flags.writeable = False
        write_png(tmp_path / "a.png", image)
        np.testing.assert_array_equal(_read_independently(tmp_path / "a.png"), image)

    def test_exception(self, tmp_path):
        with pytest.raises(ValueError, match="uint8 or uint16"):
            write_png(tmp_path / "a.png", np.zeros((2, 2), np.float32))
        with pytest.raises(ValueError, match="shape"):
            write_png(tmp_path / "a.png", np.zeros((2, 2, 2), np.uint8))
        with pytest.raises(ValueError, match="shape"):
            write_png(tmp_path / "a.png", np.zeros((0, 2, 3), np.uint8))
        assert not (tmp_path / "a.png").exists()

    def test_failed_write_names_the_file_and_leaves_nothing(self, tmp_path, monkeypatch):
        def fail(path, data):
            raise OSError(errno.ENOSPC, "No space left on device", str(path))

        monkeypatch.setattr(Path, "write_bytes", fail)
        with pytest.raises(OSError, match=r"a\.png: cannot write PNG: No space left") as raised:
            write_png(tmp_path / "a.png", np.zeros((2, 2), np.uint8))
        assert raised.value.errno == errno.ENOSPC
        assert os.listdir(tmp_path) == []

    @pytest.mark.parametrize(
        ("dtype", "shape"), [(np.uint8, (48, 64, 3)), (np.uint16, (48, 64, 3)), (np.uint16, (48, 64))]
    )
    def test_rows_that_differ_from_the_row_above(self, tmp_path, dtype, shape):
        # the Up filter wraps modulo 256: random rows, a ramp, a constant run
        image = _random_image(dtype, shape)
        ramp = (np.arange(shape[1]) * (np.iinfo(dtype).max // shape[1])).astype(dtype)
        image[10:20] = ramp[:, None] if image.ndim == 3 else ramp
        image[30:] = np.iinfo(dtype).max
        write_png(tmp_path / "a.png", image)
        read = _read_independently(tmp_path / "a.png")
        assert read.dtype == dtype and read.shape == shape
        np.testing.assert_array_equal(read, image)
        assert zlib.decompress((tmp_path / "a.png").read_bytes()[41:-16])[0] == 2  # filter type Up


class TestReadPng:
    @pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
    @pytest.mark.parametrize("shape", SHAPES)
    def test_round_trip(self, tmp_path, dtype, shape):
        image = _random_image(dtype, shape)
        write_png(tmp_path / "a.png", image)
        read = read_png(tmp_path / "a.png")
        assert read.dtype == dtype and read.shape == shape
        np.testing.assert_array_equal(read, image)

    @pytest.mark.parametrize(
        ("dtype", "shape"),
        [(np.uint8, (5, 7)), (np.uint8, (5, 7, 3)), (np.uint8, (5, 7, 4)), (np.uint16, (5, 7))],
    )
    def test_file_written_by_pillow(self, tmp_path, dtype, shape):
        image = _random_image(dtype, shape)
        Image.fromarray(image).save(tmp_path / "p.png")
        np.testing.assert_array_equal(read_png(tmp_path / "p.png"), image)

    def test_16_bit_rgb_written_by_hand(self, tmp_path):
        image = _random_image(np.uint16, (2, 3, 3))
        (tmp_path / "h.png").write_bytes(_png(3, 2, 16, 2, _scanlines(image)))
        read = read_png(tmp_path / "h.png")
        assert read[0, 0, 0] == 0x1234
        np.testing.assert_array_equal(read, image)

    def test_missing_file(self, tmp_path):
        with pytest.raises(FileNotFoundError):
            read_png(tmp_path / "missing.png")

    def test_not_a_png(self, tmp_path):
        (tmp_path / "a.png").write_bytes(b"GIF89a" + bytes(40))
        with pytest.raises(ValueError, match=r"a\.png: not a PNG"):
            read_png(tmp_path / "a.png")

    def test_truncated(self, tmp_path):
        noise = _scanlines(_random_image(np.uint16, (64, 64)))  # incompressible
        (tmp_path / "a.png").write_bytes(_png(64, 64, 16, 0, noise)[:45])
        with pytest.raises(ValueError, match=r"a\.png: .*16-bit grey.* the file is truncated or corrupt"):
            read_png(tmp_path / "a.png")

    def test_corrupt_data(self, tmp_path):
        data = bytearray(_png(4, 4, 8, 0, bytes(4 * 5)))
        data[45:49] = b"\xff\xff\xff\xff"  # inside the zlib stream
        (tmp_path / "a.png").write_bytes(bytes(data))
        with pytest.raises(ValueError, match=r"a\.png: cannot decode 8-bit grey PNG"):
            read_png(tmp_path / "a.png")

    def test_truncated_header(self, tmp_path):
        (tmp_path / "a.png").write_bytes(_png(2, 2, 8, 0, bytes(6))[:20])
        with pytest.raises(ValueError, match=r"a\.png: truncated or malformed PNG header"):
            read_png(tmp_path / "a.png")

    def test_palette_is_refused(self, tmp_path):
        # kornia_rs would return the palette indices as grey values
        palette = _chunk(b"PLTE", bytes([10, 20, 30, 40, 50, 60]))
        (tmp_path / "p.png").write_bytes(_png(2, 1, 8, 3, bytes([0, 0, 1]), palette))
        with pytest.raises(ValueError, match=r"p\.png: 8-bit palette PNG is not supported"):
            read_png(tmp_path / "p.png")

    def test_one_bit_is_refused(self, tmp_path):
        (tmp_path / "b.png").write_bytes(_png(2, 1, 1, 0, bytes([0, 0b10000000])))
        with pytest.raises(ValueError, match="1-bit grey PNG is not supported"):
            read_png(tmp_path / "b.png")


class TestPngHeaderSanity:
    def test_huge_header_in_a_tiny_file(self, tmp_path):
        # kornia_rs, given this header, fails to allocate 28 GiB and panics (a BaseException)
        (tmp_path / "bomb.png").write_bytes(_png(100_000, 100_000, 8, 2, bytes(4)))
        assert (tmp_path / "bomb.png").stat().st_size < 100
        with pytest.raises(ValueError, match=r"bomb\.png: .*100000×100000 8-bit RGB.* over the limit"):
            read_png(tmp_path / "bomb.png")

    def test_limit_counts_channels_and_bytes_per_sample(self, tmp_path):
        side = int((MAX_DECODED_BYTES / 8) ** 0.5) + 1  # 16-bit RGBA: 8 bytes a pixel
        (tmp_path / "big.png").write_bytes(_png(side, side, 16, 6, bytes(4)))
        with pytest.raises(ValueError, match=r"big\.png: .* over the limit of 1073741824 bytes"):
            read_png(tmp_path / "big.png")

    def test_more_than_the_data_can_hold(self, tmp_path):
        data = _png(4000, 4000, 8, 0, bytes(8))  # 16 MB claimed, about 16 bytes of zlib data
        (tmp_path / "a.png").write_bytes(data)
        with pytest.raises(ValueError, match=r"a\.png: .*4000×4000 8-bit grey, 16000000 bytes decoded, but"):
            read_png(tmp_path / "a.png")

    def test_a_maximally_compressed_image_is_read(self, tmp_path):
        # zeros at zlib level 9 come close to DEFLATE's ratio; the check must not refuse them
        height, width = 700, 1000
        data = _png(width, height, 16, 6, bytes(height * (1 + width * 8)))
        assert len(data) * DEFLATE_MAX_RATIO < 1.1 * height * width * 8
        (tmp_path / "zeros.png").write_bytes(data)
        image = read_png(tmp_path / "zeros.png")
        assert image.shape == (height, width, 4) and image.dtype == np.uint16 and not image.any()

    def test_empty_image(self, tmp_path):
        (tmp_path / "a.png").write_bytes(_png(0, 3, 8, 0, b""))
        with pytest.raises(ValueError, match=r"a\.png: .*0×3 8-bit grey, an empty image"):
            read_png(tmp_path / "a.png")

    def test_a_panic_in_kornia_rs_becomes_a_user_error(self, tmp_path, monkeypatch):
        # pyo3 raises Rust panics as pyo3_runtime.PanicException, a BaseException that cannot be imported
        panic = type("PanicException", (BaseException,), {"__module__": "pyo3_runtime"})

        def decode(data, shape, mode):
            raise panic("PyObject pointer is null")

        monkeypatch.setattr(kornia_rs.io, "decode_image_png_u8", decode)
        write_png(tmp_path / "a.png", np.zeros((2, 2), np.uint8))
        with pytest.raises(ValueError, match=r"a\.png: cannot decode 8-bit grey PNG: kornia_rs panicked"):
            read_png(tmp_path / "a.png")

    def test_keyboard_interrupt_is_not_swallowed(self, tmp_path, monkeypatch):
        def decode(data, shape, mode):
            raise KeyboardInterrupt

        monkeypatch.setattr(kornia_rs.io, "decode_image_png_u8", decode)
        write_png(tmp_path / "a.png", np.zeros((2, 2), np.uint8))
        with pytest.raises(KeyboardInterrupt):
            read_png(tmp_path / "a.png")
