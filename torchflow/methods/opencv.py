"""OpenCV's classical flow methods, behind the `Method` interface (OpenCV is imported lazily).

- "tvl1": TV-L1 of Zach, Pock & Bischof (DAGM 2007) in the duality formulation of Wedel et al. (2009) and
  Sánchez, Meinhardt-Llopis & Facciolo (IPOL 2013), `cv2.optflow.DualTVL1OpticalFlow_create()` with its
  defaults (needs opencv-contrib).
- "dis": Dense Inverse Search of Kroeger et al. (ECCV 2016), `cv2.DISOpticalFlow_create` preset MEDIUM.
- "farneback": polynomial expansion of Farnebäck (SCIA 2003), `cv2.calcOpticalFlowFarneback`.

Each takes the Rec. 709 luminance of the frames rounded to 8 bits, as the OpenCV implementations expect.
Install with `pip install -e ".[eval]"` (opencv-contrib-python-headless).
"""

from __future__ import annotations

import numpy as np
import torch

from torchflow.methods.horn_schunck import to_grey

__all__ = ["FARNEBACK_PARAMS", "INSTALL_HINT", "dis", "farneback", "grey_uint8", "import_cv2", "tvl1"]

INSTALL_HINT = 'pip install -e ".[eval]" (opencv-contrib-python-headless)'

FARNEBACK_PARAMS = {
    "pyr_scale": 0.5,
    "levels": 5,
    "winsize": 15,
    "iterations": 3,
    "poly_n": 5,
    "poly_sigma": 1.1,
    "flags": 0,
}


def import_cv2(method: str, contrib: bool = False):
    """The `cv2` module for `method`, or an ImportError saying how to install it (`contrib`: the method
    needs opencv-contrib's `cv2.optflow`)."""
    try:
        import cv2
    except ImportError:
        raise ImportError(f"method {method!r} needs OpenCV: {INSTALL_HINT}") from None
    if contrib and not hasattr(cv2, "optflow"):
        raise ImportError(f"method {method!r} needs OpenCV's contrib modules (cv2.optflow): {INSTALL_HINT}")
    return cv2


def grey_uint8(image: torch.Tensor) -> np.ndarray:
    """(3, H, W) or (1, H, W) float in [0, 1] -> (H, W) uint8 luminance, C-contiguous, on the CPU."""
    grey = to_grey(image.detach()[None].float())[0, 0]
    return np.ascontiguousarray((grey.clamp(0, 1) * 255).round().to(torch.uint8).cpu().numpy())


def _as_flow(flow: np.ndarray) -> torch.Tensor:
    """OpenCV's (H, W, 2) float32 flow -> (2, H, W) tensor."""
    return torch.from_numpy(np.ascontiguousarray(flow.transpose(2, 0, 1), dtype=np.float32))


def tvl1(image1: torch.Tensor, image2: torch.Tensor) -> torch.Tensor:
    """TV-L1 flow, OpenCV contrib defaults (5 scales, 5 warps, median filtering 5)."""
    cv2 = import_cv2("tvl1", contrib=True)
    solver = cv2.optflow.DualTVL1OpticalFlow_create()
    return _as_flow(solver.calc(grey_uint8(image1), grey_uint8(image2), None))


def dis(image1: torch.Tensor, image2: torch.Tensor) -> torch.Tensor:
    """DIS flow, preset MEDIUM."""
    cv2 = import_cv2("dis")
    solver = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    return _as_flow(solver.calc(grey_uint8(image1), grey_uint8(image2), None))


def farneback(image1: torch.Tensor, image2: torch.Tensor) -> torch.Tensor:
    """Farnebäck flow with `FARNEBACK_PARAMS` (5 levels so that the fastest sequences' ~30 px fit)."""
    cv2 = import_cv2("farneback")
    flow = cv2.calcOpticalFlowFarneback(grey_uint8(image1), grey_uint8(image2), None, **FARNEBACK_PARAMS)
    return _as_flow(flow)
