"""The on-disk uni-directional dataset: tiles, per-shard sample tables, manifest."""

from mtrmap.data.dataset import Dataset

__all__ = ["Dataset"]
