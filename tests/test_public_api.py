"""The names users rely on: `torchflow.__all__`, its submodules as attributes, and the scene model."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

import torchflow

# Public names of the package before its modules were grouped by role: each must stay valid.
NAMES = (
    "Augment", "CameraRig", "FlowFolderDataset", "Fragments", "Intrinsics", "Mesh", "Scene", "SceneObject",
    "SyntheticDrivingDataset", "__version__", "antialias", "backward_warp", "flow_to_color", "interpolate",
    "make_pair", "nrmse", "presets", "rasterize", "render_pair", "scene",
)  # fmt: skip
SUBMODULES = {
    "presets": "paper_sequence",
    "metrics": "flow_metrics",
    "io": "read_flo",
    "raster": "rasterize",
    "methods": "get_method",
    "scene": "load_scene",
}
SCENE_MODEL = (
    "Mesh", "SceneObject", "CameraRig", "Scene", "Lighting", "Static", "ConstantVelocity", "OnboardCamera",
    "Keyframes", "CameraAxes", "Trajectory", "load_scene", "SceneFileError",
)  # fmt: skip

# The names of torchflow.truth: the table of outputs and its sets are those of torchflow.truth.outputs.
TRUTH = (
    "DEFAULT_OUTPUTS", "IMAGE_OUTPUTS", "MOTION_3D_OUTPUTS", "OUTPUTS", "STEREO_OUTPUTS", "TABLE", "Output",
    "PairOptions", "check_outputs", "render_pair", "render_sequence",
)  # fmt: skip


@pytest.mark.parametrize("name", NAMES)
def test_name_is_exported(name):
    assert name in torchflow.__all__ and getattr(torchflow, name) is not None


def test_all_lists_only_real_names():
    assert [name for name in torchflow.__all__ if not hasattr(torchflow, name)] == []


@pytest.mark.parametrize(("module", "member"), sorted(SUBMODULES.items()))
def test_submodules_are_attributes_after_a_bare_import(module, member):
    # in a fresh interpreter, so that no other test has imported the submodule already
    code = f"import torchflow; print(callable(torchflow.{module}.{member}))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"


@pytest.mark.parametrize("name", SCENE_MODEL)
def test_scene_exports_its_model(name):
    assert name in torchflow.scene.__all__ and hasattr(torchflow.scene, name)


@pytest.mark.parametrize("name", TRUTH)
def test_truth_exports_its_names(name):
    from torchflow.truth import outputs

    assert name in torchflow.truth.__all__ and hasattr(torchflow.truth, name)
    if hasattr(outputs, name):
        assert getattr(torchflow.truth, name) is getattr(outputs, name)


def test_version_is_the_package_metadata():
    from importlib.metadata import version

    assert torchflow.__version__ == version("torchflow")


@pytest.mark.parametrize(
    "old", ["torchflow.flow", "torchflow.dataset", "torchflow.texturing", "torchflow.cli", "torchflow.bench"]
)
def test_no_shims_left_at_old_module_paths(old):
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module(old)
