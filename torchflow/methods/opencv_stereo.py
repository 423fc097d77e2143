"""OpenCV's stereo matchers, behind the `StereoMethod` interface (OpenCV is imported lazily).

- "sgbm": semi-global matching of Hirschmüller ("Stereo Processing by Semiglobal Matching and Mutual
  Information", TPAMI 2008) as `cv2.StereoSGBM_create`, 3-way mode, 5 x 5 blocks, the P1/P2 smoothness
  penalties of OpenCV's stereo_match sample (8 and 32 × block area).
- "bm": block matching (Konolige, "Small Vision Systems", ISRR 1997), `cv2.StereoBM_create`, 15 x 15
  blocks.

Each matches the Rec. 709 luminance of the images rounded to 8 bits. The disparity search range is
`num_disparities(width)` pixels; OpenCV marks pixels without a match below the minimum disparity, which
come back as NaN. Install with `pip install -e ".[eval]"`.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from torchflow.methods.opencv import grey_uint8, import_cv2

__all__ = ["BM_BLOCK", "MAX_DISPARITIES", "SGBM_BLOCK", "bm", "num_disparities", "sgbm"]

SGBM_BLOCK = 5
BM_BLOCK = 15
MAX_DISPARITIES = 256


def num_disparities(width: int) -> int:
    """OpenCV's search range for an image `width` px wide: a sixth of the width rounded up to a multiple
    of 16 (OpenCV's requirement), at least 16 and at most `MAX_DISPARITIES`. The paper's scenes reach
    0.15 × width at a 0.54 m baseline; OpenCV leaves the leftmost `num_disparities` columns without a
    match, so a wider range costs outliers there."""
    return int(min(MAX_DISPARITIES, max(16, 16 * math.ceil(width / 6 / 16))))


def _as_disparity(fixed_point: np.ndarray) -> torch.Tensor:
    """OpenCV's (H, W) int16 disparity in 1/16 px -> (H, W) float32 pixels, NaN where there is no match."""
    disparity = torch.from_numpy(fixed_point.astype(np.float32) / 16.0)
    return disparity.masked_fill(disparity < 0, math.nan)


def sgbm(left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
    """Disparity of `left` by OpenCV StereoSGBM (module docstring)."""
    cv2 = import_cv2("sgbm")
    area = SGBM_BLOCK * SGBM_BLOCK
    matcher = cv2.StereoSGBM_create(
        minDisparity=0, numDisparities=num_disparities(left.shape[-1]), blockSize=SGBM_BLOCK,
        P1=8 * area, P2=32 * area, disp12MaxDiff=1, uniquenessRatio=10, speckleWindowSize=100,
        speckleRange=2, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    )  # fmt: skip
    return _as_disparity(matcher.compute(grey_uint8(left), grey_uint8(right)))


def bm(left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
    """Disparity of `left` by OpenCV StereoBM (module docstring)."""
    cv2 = import_cv2("bm")
    matcher = cv2.StereoBM_create(numDisparities=num_disparities(left.shape[-1]), blockSize=BM_BLOCK)
    return _as_disparity(matcher.compute(grey_uint8(left), grey_uint8(right)))
