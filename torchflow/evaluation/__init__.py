"""Evaluation: flow error metrics, back-warp validation (NRMSE) and the evaluation of flow methods on the
paper's sequences."""

from torchflow.evaluation import metrics
from torchflow.evaluation.validate import backward_warp, nrmse

__all__ = ["backward_warp", "metrics", "nrmse"]
