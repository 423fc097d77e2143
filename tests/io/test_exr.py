from __future__ import annotations

import numpy as np
import OpenEXR
import pytest
import torch

from torchflow.io import read_exr, read_exr_depth, read_exr_flow, write_exr, write_exr_depth, write_exr_flow
from torchflow.io.exr import COMPRESSIONS


def _random_float32_bits(shape, seed=0) -> np.ndarray:
    """Every float32 bit pattern is possible: NaN payloads, ±inf, -0.0, subnormals."""
    bits = np.random.default_rng(seed).integers(0, 2**32, shape, dtype=np.uint64).astype(np.uint32)
    bits.flat[:4] = [0x80000000, 0x00000001, 0x7F800000, 0x7FC00001]  # -0.0, subnormal, inf, NaN
    return bits.view(np.float32)


def _bits(tensor: torch.Tensor) -> np.ndarray:
    return tensor.numpy().view(np.uint32)


class TestWriteExr:
    def test_round_trip_bit_exact(self, tmp_path):
        channels = {"R": _random_float32_bits((6, 5), 0), "layer.Z": _random_float32_bits((6, 5), 1)}
        write_exr(tmp_path / "a.exr", {name: torch.from_numpy(a) for name, a in channels.items()})
        read = read_exr(tmp_path / "a.exr")
        assert sorted(read) == ["R", "layer.Z"]
        for name, array in channels.items():
            assert read[name].dtype == torch.float32 and read[name].shape == (6, 5)
            np.testing.assert_array_equal(_bits(read[name]), array.view(np.uint32))

    def test_readable_by_openexr(self, tmp_path, device):
        depth = torch.rand(3, 4, device=device)
        write_exr(tmp_path / "a.exr", {"Z": depth})
        channel = OpenEXR.File(str(tmp_path / "a.exr"), separate_channels=True).channels()["Z"]
        assert channel.type() == OpenEXR.FLOAT
        np.testing.assert_array_equal(channel.pixels, depth.cpu().numpy())

    @pytest.mark.parametrize("compression", sorted(COMPRESSIONS))
    def test_every_compression_round_trips_bit_exact(self, tmp_path, compression):
        bits = _random_float32_bits((40, 33), 2)
        write_exr(tmp_path / "a.exr", {"Z": torch.from_numpy(bits)}, compression)
        header = OpenEXR.File(str(tmp_path / "a.exr")).header()
        assert header["compression"] == COMPRESSIONS[compression]
        np.testing.assert_array_equal(_bits(read_exr(tmp_path / "a.exr")["Z"]), bits.view(np.uint32))

    def test_flow_uncompressed_and_depth_zip_by_default(self, tmp_path):
        write_exr_flow(tmp_path / "f.exr", torch.rand(2, 3, 4))
        write_exr_depth(tmp_path / "z.exr", torch.rand(3, 4))
        assert OpenEXR.File(str(tmp_path / "f.exr")).header()["compression"] == OpenEXR.NO_COMPRESSION
        assert OpenEXR.File(str(tmp_path / "z.exr")).header()["compression"] == OpenEXR.ZIP_COMPRESSION

    def test_exception(self, tmp_path):
        with pytest.raises(ValueError, match="at least one channel"):
            write_exr(tmp_path / "a.exr", {})
        with pytest.raises(ValueError, match="same shape"):
            write_exr(tmp_path / "a.exr", {"u": torch.zeros(2, 3), "v": torch.zeros(3, 2)})
        with pytest.raises(ValueError, match=r"channels\['Z'\] must have shape \(H, W\)"):
            write_exr(tmp_path / "a.exr", {"Z": torch.zeros(1, 2, 3)})
        with pytest.raises(ValueError, match="non-empty strings"):
            write_exr(tmp_path / "a.exr", {"": torch.zeros(2, 3)})
        with pytest.raises(
            ValueError, match="compression must be one of none, rle, zips, zip, piz, got 'b44'"
        ):
            write_exr(tmp_path / "a.exr", {"Z": torch.zeros(2, 3)}, "b44")
        assert not (tmp_path / "a.exr").exists()


class TestReadExr:
    def test_half_channel_written_by_openexr(self, tmp_path):
        half = np.linspace(-3, 3, 12, dtype=np.float16).reshape(3, 4)
        OpenEXR.File({}, {"Y": half}).write(str(tmp_path / "h.exr"))
        read = read_exr(tmp_path / "h.exr")["Y"]
        assert read.dtype == torch.float32
        np.testing.assert_array_equal(read.numpy(), half.astype(np.float32))

    def test_missing_file(self, tmp_path):
        with pytest.raises(FileNotFoundError):
            read_exr(tmp_path / "missing.exr")

    def test_not_an_exr(self, tmp_path):
        (tmp_path / "a.exr").write_bytes(b"PIEH" + bytes(20))
        with pytest.raises(ValueError, match=r"a\.exr: not an OpenEXR file"):
            read_exr(tmp_path / "a.exr")

    @pytest.mark.parametrize("keep", [0.3, 0.97])
    def test_truncated(self, tmp_path, keep):
        write_exr(tmp_path / "a.exr", {"Z": torch.rand(64, 64)})
        data = (tmp_path / "a.exr").read_bytes()
        (tmp_path / "a.exr").write_bytes(data[: int(len(data) * keep)])
        with pytest.raises(ValueError, match=r"a\.exr: .*(truncated|cannot read)"):
            read_exr(tmp_path / "a.exr")

    def test_uint_channel(self, tmp_path):
        OpenEXR.File({}, {"id": np.ones((2, 2), np.uint32)}).write(str(tmp_path / "i.exr"))
        with pytest.raises(ValueError, match=r"i\.exr: channel 'id' is UINT"):
            read_exr(tmp_path / "i.exr")


class TestExrFlow:
    def test_round_trip_bit_exact(self, tmp_path, device):
        flow = torch.from_numpy(_random_float32_bits((2, 4, 7)))
        write_exr_flow(tmp_path / "f.exr", flow.to(device))
        assert sorted(read_exr(tmp_path / "f.exr")) == ["u", "v"]
        read = read_exr_flow(tmp_path / "f.exr")
        assert read.shape == (2, 4, 7) and read.dtype == torch.float32
        np.testing.assert_array_equal(_bits(read), _bits(flow))

    def test_missing_channels(self, tmp_path):
        write_exr(tmp_path / "a.exr", {"u": torch.zeros(2, 3), "Z": torch.zeros(2, 3)})
        with pytest.raises(ValueError, match=r"a\.exr: flow needs .*'u' and 'v', the file has \['Z', 'u'\]"):
            read_exr_flow(tmp_path / "a.exr")

    def test_exception(self, tmp_path):
        with pytest.raises(ValueError, match=r"flow must have shape \(2, H, W\)"):
            write_exr_flow(tmp_path / "f.exr", torch.zeros(3, 4, 5))


class TestExrDepth:
    def test_round_trip_bit_exact(self, tmp_path):
        depth = torch.from_numpy(_random_float32_bits((5, 3)))
        write_exr_depth(tmp_path / "d.exr", depth)
        assert list(read_exr(tmp_path / "d.exr")) == ["Z"]
        np.testing.assert_array_equal(_bits(read_exr_depth(tmp_path / "d.exr")), _bits(depth))

    def test_missing_channel(self, tmp_path):
        write_exr_flow(tmp_path / "f.exr", torch.zeros(2, 3, 4))
        with pytest.raises(ValueError, match=r"f\.exr: depth needs channel 'Z'"):
            read_exr_depth(tmp_path / "f.exr")

    def test_exception(self, tmp_path):
        with pytest.raises(ValueError, match=r"depth must have shape \(H, W\)"):
            write_exr_depth(tmp_path / "d.exr", torch.zeros(1, 4, 5))
