"""The scene model and its builders: meshes, rigid objects on trajectories, the camera rig, textures and
light; paths along lanes (`paths`); procedural builders (primitives, the urban street, textures, street
layouts and furniture in `builders`), the paper's sequences (`presets`), random scenes, scene files
(`load_scene`) and mesh files with their materials (`load_mesh`)."""

from torchflow.scene.deformation import Deformation, VertexAnimation
from torchflow.scene.factors import Factors, Fog, LightChange, Materials, MotionBlur, Sensor, Shadows
from torchflow.scene.lighting import Lighting
from torchflow.scene.loading import MeshFile, load_mesh
from torchflow.scene.loading.scene_files import load_scene
from torchflow.scene.loading.schema import SceneFileError
from torchflow.scene.mesh import Mesh
from torchflow.scene.parts import Part, PartMotion, Rolling, Spin
from torchflow.scene.paths import Arc, CentreLine, LanePath, Line
from torchflow.scene.scene import CameraRig, Scene, SceneGeometry, SceneObject
from torchflow.scene.skinning import Channel, Skin
from torchflow.scene.trajectory import (
    CameraAxes,
    ConstantVelocity,
    Keyframes,
    OnboardCamera,
    Static,
    Trajectory,
)

__all__ = [
    "Arc",
    "CameraAxes",
    "CameraRig",
    "Channel",
    "CentreLine",
    "ConstantVelocity",
    "Deformation",
    "Factors",
    "Fog",
    "Keyframes",
    "LanePath",
    "LightChange",
    "Lighting",
    "Line",
    "Materials",
    "Mesh",
    "MeshFile",
    "MotionBlur",
    "OnboardCamera",
    "Part",
    "PartMotion",
    "Rolling",
    "Scene",
    "SceneFileError",
    "SceneGeometry",
    "SceneObject",
    "Sensor",
    "Shadows",
    "Skin",
    "Spin",
    "Static",
    "Trajectory",
    "VertexAnimation",
    "load_mesh",
    "load_scene",
]
