from __future__ import annotations

import cv2
import kornia_rs.io
import numpy as np
import pytest
import torch

from torchflow.io import read_kitti_flow, write_kitti_flow, write_png


class TestWriteKittiFlow:
    def test_encoding_on_disk(self, tmp_path):
        flow = torch.tensor([[[1.0, -0.5]], [[2.0, 0.25]]])  # 2×1×2
        valid = torch.tensor([[True, False]])
        write_kitti_flow(tmp_path / "k.png", flow, valid)
        image = cv2.imread(str(tmp_path / "k.png"), cv2.IMREAD_UNCHANGED)[:, :, ::-1]  # H×W×(R, G, B)
        assert image.dtype == np.uint16
        np.testing.assert_array_equal(image[0, 0], [32768 + 64, 32768 + 128, 1])
        np.testing.assert_array_equal(image[0, 1], [0, 0, 0])

    def test_round_trip_within_half_a_step(self, tmp_path, device):
        flow = (torch.rand(2, 6, 9, dtype=torch.float64) - 0.5) * 1000  # ±500 px
        valid = torch.rand(6, 9) > 0.3
        write_kitti_flow(tmp_path / "k.png", flow.to(device), valid.to(device))
        read, read_valid = read_kitti_flow(tmp_path / "k.png")
        assert read.dtype == torch.float32 and read.shape == (2, 6, 9)
        assert read_valid.dtype == torch.bool and read_valid.shape == (6, 9)
        assert torch.equal(read_valid, valid)
        assert (read.double() - flow)[:, valid].abs().max() <= 1 / 128
        assert torch.all(read[:, ~valid] == 0)

    def test_non_finite_flow_is_invalid(self, tmp_path):
        flow = torch.zeros(2, 2, 2)
        flow[0, 0, 0] = float("nan")
        flow[1, 1, 1] = float("inf")
        write_kitti_flow(tmp_path / "k.png", flow)
        _, valid = read_kitti_flow(tmp_path / "k.png")
        assert torch.equal(valid, torch.tensor([[False, True], [True, False]]))

    def test_clamped_to_the_encodable_range(self, tmp_path):
        write_kitti_flow(tmp_path / "k.png", torch.tensor([[[-600.0, 600.0]], [[0.0, 0.0]]]))
        flow, valid = read_kitti_flow(tmp_path / "k.png")
        assert valid.all()
        np.testing.assert_array_equal(flow[0, 0].numpy(), [-512.0, (65535 - 32768) / 64])

    @pytest.mark.parametrize("dtype", [torch.float16, torch.float32, torch.float64])
    def test_stored_values_are_the_float64_rounding(self, tmp_path, dtype):
        generator = torch.Generator().manual_seed(0)
        ties = (torch.randint(-40000, 40000, (2, 5, 60), generator=generator) + 0.5) / 64  # k + 1/2 steps
        noise = torch.randn(2, 5, 60, generator=generator, dtype=torch.float64) * 300
        flow = torch.cat((ties, noise), 1).to(dtype)
        flow[0, 0, :4] = torch.tensor([6e4, -6e4, 511.99, -512.01], dtype=dtype)
        valid = torch.rand(10, 60, generator=generator) > 0.2
        write_kitti_flow(tmp_path / "k.png", flow, valid)
        stored = cv2.imread(str(tmp_path / "k.png"), cv2.IMREAD_UNCHANGED)[:, :, ::-1]  # H×W×(R, G, B)
        expected = np.clip(np.rint(flow.double().numpy() * 64 + 2**15), 0, 65535) * valid.numpy()
        np.testing.assert_array_equal(stored[:, :, :2].transpose(2, 0, 1), expected)
        np.testing.assert_array_equal(stored[:, :, 2], valid.numpy())

    def test_exception(self, tmp_path):
        with pytest.raises(ValueError, match=r"flow must have shape \(2, H, W\)"):
            write_kitti_flow(tmp_path / "k.png", torch.zeros(2, 3))
        with pytest.raises(ValueError, match=r"valid must have shape \(3, 4\)"):
            write_kitti_flow(tmp_path / "k.png", torch.zeros(2, 3, 4), torch.ones(4, 3, dtype=torch.bool))
        assert not (tmp_path / "k.png").exists()


class TestReadKittiFlow:
    def test_file_written_by_kornia_rs(self, tmp_path):
        image = np.zeros((2, 3, 3), np.uint16)  # H×W×(R, G, B)
        image[..., 0] = [[32768, 32768 + 64 * 3, 32768 - 32], [0, 65535, 32768]]
        image[..., 1] = [[32768 + 1, 32768, 32768 - 64 * 7], [0, 0, 32768]]
        image[..., 2] = [[1, 1, 1], [0, 1, 1]]
        kornia_rs.io.write_image_png_u16(str(tmp_path / "k.png"), image, "rgb")
        flow, valid = read_kitti_flow(tmp_path / "k.png")
        np.testing.assert_array_equal(valid.numpy(), [[True, True, True], [False, True, True]])
        np.testing.assert_array_equal(flow[0].numpy(), [[0, 3, -0.5], [0, 32767 / 64, 0]])
        np.testing.assert_array_equal(flow[1].numpy(), [[1 / 64, 0, -7], [0, -512, 0]])

    def test_missing_file(self, tmp_path):
        with pytest.raises(FileNotFoundError):
            read_kitti_flow(tmp_path / "missing.png")

    def test_8_bit_png(self, tmp_path):
        write_png(tmp_path / "k8.png", np.zeros((2, 2, 3), np.uint8))
        with pytest.raises(ValueError, match=r"k8\.png: a KITTI flow PNG is 16-bit RGB, .* 8-bit RGB"):
            read_kitti_flow(tmp_path / "k8.png")

    def test_16_bit_grey_png(self, tmp_path):
        write_png(tmp_path / "disp.png", np.zeros((2, 2), np.uint16))  # a KITTI disparity map, say
        with pytest.raises(ValueError, match=r"disp\.png: .* this one is 16-bit grey"):
            read_kitti_flow(tmp_path / "disp.png")
