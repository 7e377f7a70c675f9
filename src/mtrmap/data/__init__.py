"""Data between the stages: the on-disk uni-directional dataset (tiles, per-shard sample tables,
manifest: :mod:`.dataset`, which needs pyarrow, the ``sim`` extra), patch extraction
(:mod:`.patches`) and the observed share of a robot's footprint (:mod:`.observed`, which the
runtime install's mapping reads). ``Dataset`` is loaded on first use, so the runtime install
imports the rest without pyarrow."""

from importlib import import_module


def __getattr__(name: str):
    if name == "Dataset":
        return import_module("mtrmap.data.dataset").Dataset
    raise AttributeError(f"module 'mtrmap.data' has no attribute {name!r}")


__all__ = ["Dataset"]
