"""Reading files into the scene model, apart from building scenes in code: mesh files with their own
materials (`load_mesh`: geometry, texture coordinates, vertex colours, per-face materials, textures) and
the images of their textures (decoded once, sRGB to linear); the skins and animations of glTF files
(`load_rig`) and vertex animations (`load_vertex_animation`)."""

from torchflow.scene.loading.deformation_files import load_vertex_animation
from torchflow.scene.loading.gltf_skins import GltfRig, load_rig
from torchflow.scene.loading.mesh_files import FIRST_FILE_MATERIAL, MeshFile, load_mesh, mesh_geometry
from torchflow.scene.loading.mesh_materials import FileMaterial
from torchflow.scene.loading.texture_images import read_texture_image, srgb_to_linear

__all__ = [
    "FIRST_FILE_MATERIAL",
    "FileMaterial",
    "GltfRig",
    "MeshFile",
    "load_mesh",
    "load_rig",
    "load_vertex_animation",
    "mesh_geometry",
    "read_texture_image",
    "srgb_to_linear",
]
