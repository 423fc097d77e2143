"""Ground truth between frames of a scene: flow under ego and object motion, and occlusion masks."""

from torchflow.truth.flow import (
    DEFAULT_OUTPUTS,
    MASK_BEHIND,
    MASK_LEAVES,
    MASK_OCCLUDED,
    MASK_SKY,
    MASK_VALID,
    OUTPUTS,
    point_flow,
    ray_triangle,
    render_pair,
)

__all__ = [
    "DEFAULT_OUTPUTS",
    "MASK_BEHIND",
    "MASK_LEAVES",
    "MASK_OCCLUDED",
    "MASK_SKY",
    "MASK_VALID",
    "OUTPUTS",
    "point_flow",
    "ray_triangle",
    "render_pair",
]
