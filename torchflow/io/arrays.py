"""Shape and dtype checks shared by the writers: tensors (or arrays) in, contiguous numpy arrays out."""

from __future__ import annotations

import numpy as np
import torch

from torchflow.errors import UserError

__all__ = ["float_array"]


def float_array(
    value, name: str, *, channels: int | None = None, dtype: torch.dtype = torch.float32
) -> np.ndarray:
    """`value` as a C-contiguous CPU numpy array of `dtype`, after checking its shape.

    Args:
        value: a floating-point tensor or array, on any device, of shape (H, W), or (channels, H, W)
            when `channels` is given; H, W > 0.
        name: the argument name for error messages.
        channels: the leading dimension expected, or None for a plane (H, W).
        dtype: the dtype of the array returned.

    Returns:
        A numpy array of the same shape, detached from autograd.
    """
    tensor = torch.as_tensor(value)
    if not tensor.is_floating_point():
        raise UserError(f"{name} must be a floating-point tensor, got {tensor.dtype}")
    expected, ndim = ("(H, W)", 2) if channels is None else (f"({channels}, H, W)", 3)
    if tensor.ndim != ndim or (channels is not None and tensor.shape[0] != channels) or tensor.numel() == 0:
        raise UserError(f"{name} must have shape {expected} with H, W > 0, got {tuple(tensor.shape)}")
    return np.ascontiguousarray(tensor.detach().to("cpu", dtype).numpy())
