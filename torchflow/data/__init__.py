"""The data pipeline: the on-the-fly dataset, exact augmentation, photometric jitter, export to disk and
the folder dataset that reads exports (and Sintel-style folders) back."""

from torchflow.data.augment import Augment
from torchflow.data.dataset import SyntheticDrivingDataset, worker_init
from torchflow.data.flow_folder import FlowFolderDataset
from torchflow.data.samples import make_pair

__all__ = ["Augment", "FlowFolderDataset", "SyntheticDrivingDataset", "make_pair", "worker_init"]
