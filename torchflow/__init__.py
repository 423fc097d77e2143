"""torchflow: synthetic driving sequences with exact ground-truth optical flow, in pure PyTorch."""

from torchflow import presets, scene
from torchflow.augment import Augment
from torchflow.camera import Intrinsics
from torchflow.dataset import SyntheticDrivingDataset, make_pair
from torchflow.flow import render_pair
from torchflow.flow_folder import FlowFolderDataset
from torchflow.raster import Fragments, antialias, interpolate, rasterize
from torchflow.scene.mesh import Mesh
from torchflow.scene.scene import CameraRig, Scene, SceneObject
from torchflow.validate import backward_warp, nrmse
from torchflow.viz import flow_to_color

__version__ = "0.1.0"

__all__ = [
    "Augment",
    "CameraRig",
    "FlowFolderDataset",
    "Fragments",
    "Intrinsics",
    "Mesh",
    "Scene",
    "SceneObject",
    "SyntheticDrivingDataset",
    "__version__",
    "antialias",
    "backward_warp",
    "flow_to_color",
    "interpolate",
    "make_pair",
    "nrmse",
    "presets",
    "rasterize",
    "render_pair",
    "scene",
]
