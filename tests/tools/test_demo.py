"""The demo's stereo pictures: the KITTI disparity colours and the files it writes."""

from __future__ import annotations

import numpy as np
from PIL import Image

from torchflow.scene.classes import CLASS_COLOURS, SemanticClass
from torchflow.tools import demo


class TestDisparityColours:
    def test_black_at_zero_and_nan_white_at_the_top(self):
        values = np.array([[0.0, np.nan, 10.0, 20.0]])
        colours = demo.disparity_colours(values, max_disparity=20.0)
        assert colours.shape == (1, 4, 3) and colours.dtype == np.uint8
        assert colours[0, 0].tolist() == [0, 0, 0] and colours[0, 1].tolist() == [0, 0, 0]
        assert colours[0, 3].tolist() == [255, 255, 255]
        # the devkit's map is continuous: neighbouring disparities get neighbouring colours
        ramp = demo.disparity_colours(np.linspace(0, 1, 1001)[None], 1.0)[0].astype(int)
        assert int(np.abs(np.diff(ramp, axis=0)).max()) <= 6


def test_stereo_pictures(tmp_path):
    demo._demo_stereo(tmp_path, 64, 48, "cpu")
    for name in ("image_right1.png", "disparity.png", "class.png"):
        assert np.array(Image.open(tmp_path / name)).shape == (48, 64, 3)
    classes = {tuple(c) for c in np.array(Image.open(tmp_path / "class.png")).reshape(-1, 3).tolist()}
    assert classes <= {CLASS_COLOURS[c] for c in SemanticClass} and len(classes) >= 5
