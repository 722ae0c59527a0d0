"""Reward-free datasets: HDF5 storage (ExORL layout), collectors (random, RND) and the ExORL importer."""

from fbconstrain.data.dataset import Dataset, DatasetWriter, Transitions, create_dataset, latest_dataset, load_dataset

__all__ = ["Dataset", "DatasetWriter", "Transitions", "create_dataset", "latest_dataset", "load_dataset"]
