"""The scene model and its builders: meshes, rigid objects on trajectories, the camera rig, textures and
light; procedural builders (primitives, the urban street, textures), the paper's sequences (`presets`),
random scenes, and scene files (`load_scene`)."""

from torchflow.scene.factors import Factors, Fog, LightChange, Materials, MotionBlur, Sensor, Shadows
from torchflow.scene.files import load_scene
from torchflow.scene.lighting import Lighting
from torchflow.scene.mesh import Mesh
from torchflow.scene.scene import CameraRig, Scene, SceneGeometry, SceneObject
from torchflow.scene.schema import SceneFileError
from torchflow.scene.trajectory import (
    CameraAxes,
    ConstantVelocity,
    Keyframes,
    OnboardCamera,
    Static,
    Trajectory,
)

__all__ = [
    "CameraAxes",
    "CameraRig",
    "ConstantVelocity",
    "Factors",
    "Fog",
    "Keyframes",
    "LightChange",
    "Lighting",
    "Materials",
    "Mesh",
    "MotionBlur",
    "OnboardCamera",
    "Scene",
    "SceneFileError",
    "SceneGeometry",
    "SceneObject",
    "Sensor",
    "Shadows",
    "Static",
    "Trajectory",
    "load_scene",
]
