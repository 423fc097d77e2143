"""Readers and writers of image and flow files: Middlebury .flo, KITTI flow and disparity PNG, OpenEXR, PNG.

Every writer writes atomically (`torchflow.io.atomic`): a temporary file in the same folder, renamed into
place, removed on error.
"""

from torchflow.io.exr import (
    read_exr,
    read_exr_depth,
    read_exr_flow,
    write_exr,
    write_exr_depth,
    write_exr_flow,
)
from torchflow.io.flo import read_flo, write_flo
from torchflow.io.kitti import read_kitti_disparity, read_kitti_flow, write_kitti_disparity, write_kitti_flow
from torchflow.io.png import read_png, write_png

__all__ = [
    "read_exr",
    "read_exr_depth",
    "read_exr_flow",
    "read_flo",
    "read_kitti_disparity",
    "read_kitti_flow",
    "read_png",
    "write_exr",
    "write_exr_depth",
    "write_exr_flow",
    "write_flo",
    "write_kitti_disparity",
    "write_kitti_flow",
    "write_png",
]
