from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from torchflow.errors import UserError
from torchflow.io import read_kitti_disparity, write_kitti_disparity, write_kitti_flow


class TestWriteKittiDisparity:
    def test_encoding_on_disk(self, tmp_path):
        disparity = torch.tensor([[1.5, float("nan"), 0.0, 300.0]])
        write_kitti_disparity(tmp_path / "d.png", disparity)
        image = cv2.imread(str(tmp_path / "d.png"), cv2.IMREAD_UNCHANGED)
        assert image.dtype == np.uint16 and image.shape == (1, 4)
        np.testing.assert_array_equal(image[0], [384, 0, 1, 65535])  # 0 px valid: 1/256, 300 px clamped

    def test_valid_mask_and_shape_checked(self, tmp_path, device):
        disparity = torch.ones(2, 3, device=device)
        valid = torch.tensor([[True, False, True], [False, True, True]], device=device)
        write_kitti_disparity(tmp_path / "d.png", disparity, valid)
        _, read_valid = read_kitti_disparity(tmp_path / "d.png")
        assert torch.equal(read_valid, valid.cpu())
        with pytest.raises(UserError, match="valid must have shape"):
            write_kitti_disparity(tmp_path / "d.png", disparity, valid[:1])


class TestReadKittiDisparity:
    def test_round_trip_within_half_a_step(self, tmp_path):
        disparity = torch.rand(6, 9, dtype=torch.float64) * 200
        disparity[0, :3] = float("nan")
        write_kitti_disparity(tmp_path / "d.png", disparity)
        read, valid = read_kitti_disparity(tmp_path / "d.png")
        assert read.dtype == torch.float32 and read.shape == (6, 9) and valid.dtype == torch.bool
        assert torch.equal(valid, disparity.isfinite())
        assert (read.double() - disparity)[valid].abs().max() <= 1 / 512
        assert (read[~valid] == 0).all()

    def test_refuses_a_flow_png(self, tmp_path):
        write_kitti_flow(tmp_path / "f.png", torch.zeros(2, 2, 2))
        with pytest.raises(UserError, match="16-bit grey, this one is 16-bit RGB"):
            read_kitti_disparity(tmp_path / "f.png")
