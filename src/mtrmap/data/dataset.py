"""The uni-directional dataset on disk, and a reader for it.

Layout of a dataset folder::

    manifest.json        config, seed, package version, tiles (split, sha256), shards
                         (sha256, counts), counts per split and label -- written last
    plan.json            the resolved config, written first; a re-run must match it
    tiles/tile_NNNNN.npz heights, resolution, origin, kind_names, kind_map (the terrain)
    shards/*.parquet     one row per sample: where (tile, row, col, x, y, heading), what
                         happened (the raw outcome columns), label, terrain kind, split

Patches are cut from the tiles at training time; nothing derived from them is stored.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from mtrmap.config import from_dict
from mtrmap.errors import MtrmapError
from mtrmap.fsutil import atomic_path, save_npz
from mtrmap.grid import ElevationMap
from mtrmap.robot import RobotSpec

MANIFEST, PLAN = "manifest.json", "plan.json"
DATASET_FORMAT = "mtrmap.dataset/1"


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_table(path: Path, columns: dict) -> None:
    """Write a sample table as Parquet, atomically."""
    table = pa.table(
        {k: np.asarray(v) if not isinstance(v, list) else v for k, v in columns.items()}
    )
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")


def read_table(path: Path) -> dict[str, np.ndarray]:
    """A Parquet sample table as {column: array}."""
    table = pq.read_table(path)
    return {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}


@dataclass(frozen=True)
class TileRecord:
    """One tile of a dataset: its file, split and terrain."""

    index: int
    name: str
    split: str
    path: Path


class Dataset:
    """Read access to a finished dataset folder.

    ``samples(split)`` returns the sample table as columns; ``tile(index)`` the elevation map
    and per-cell terrain kinds a sample's ``tile_index`` refers to.
    """

    def __init__(self, root: str | Path):
        self.root = Path(root)
        path = self.root / MANIFEST
        if not path.is_file():
            hint = (
                " (simulation unfinished: re-run the same command)"
                if (self.root / PLAN).is_file()
                else ""
            )
            raise MtrmapError(f"{self.root} is not a finished mtrmap dataset: no {MANIFEST}{hint}")
        self.manifest = json.loads(path.read_text())
        self.tiles = [
            TileRecord(t["index"], t["name"], t["split"], self.root / "tiles" / t["file"])
            for t in self.manifest["tiles"]
        ]
        self._cache: dict[int, tuple[ElevationMap, np.ndarray, tuple[str, ...]]] = {}

    def robot(self):
        """The :class:`~mtrmap.robot.RobotSpec` the dataset was simulated with."""
        return from_dict(RobotSpec, self.manifest["config"]["sim"]["robot"], where="dataset robot")

    def samples(self, split: str | None = None) -> dict[str, np.ndarray]:
        """All samples (of one split), columns concatenated over shards in manifest order."""
        shards = [s for s in self.manifest["shards"] if split is None or s["split"] == split]
        if not shards:
            raise MtrmapError(f"{self.root} has no samples in split {split!r}")
        tables = [read_table(self.root / "shards" / s["file"]) for s in shards]
        return {k: np.concatenate([t[k] for t in tables]) for k in tables[0]}

    def tile(self, index: int) -> tuple[ElevationMap, np.ndarray, tuple[str, ...]]:
        """(elevation, kind_map, kind_names) of tile ``index`` (cached)."""
        if index not in self._cache:
            self._cache[index] = load_dataset_tile(self.tiles[index].path)
        return self._cache[index]

    def verify(self) -> None:
        """Check every file against the manifest's checksums."""
        entries = [("tiles", t) for t in self.manifest["tiles"]]
        entries += [("shards", s) for s in self.manifest["shards"]]
        for folder, entry in entries:
            path = self.root / folder / entry["file"]
            if not path.is_file() or sha256_file(path) != entry["sha256"]:
                raise MtrmapError(f"{path} does not match its checksum in the manifest")


def save_dataset_tile(path: Path, emap: ElevationMap, kind_map: np.ndarray, kinds) -> None:
    save_npz(
        path,
        {
            "heights": emap.heights,
            "resolution": np.float64(emap.resolution),
            "origin": np.asarray(emap.origin, np.float64),
            "kind_names": np.array(list(kinds)),
            "kind_map": kind_map.astype(np.uint8),
        },
    )


def load_dataset_tile(path: Path) -> tuple[ElevationMap, np.ndarray, tuple[str, ...]]:
    with np.load(path, allow_pickle=False) as data:
        emap = ElevationMap.from_array(
            data["heights"], float(data["resolution"]), tuple(data["origin"])
        )
        return emap, data["kind_map"], tuple(str(k) for k in data["kind_names"])


def label_balance(
    samples: dict[str, np.ndarray], by: str = "kind"
) -> list[tuple[str, int, float, float]]:
    """(group, samples, traversable fraction, invalid fraction) per value of column ``by``."""
    rows = []
    for value in sorted(set(samples[by].tolist())):
        sel = samples[by] == value
        labels = samples["label"][sel]
        rows.append(
            (str(value), int(sel.sum()), float((labels == 1).mean()), float((labels == -1).mean()))
        )
    return rows


def describe(ds: Dataset) -> str:
    """A text report: counts per split and label, label balance per terrain type and heading."""
    lines = [f"dataset {ds.root} ({len(ds.tiles)} tiles, seed {ds.manifest['seed']})"]
    for split, c in ds.manifest["counts"].items():
        lines.append(
            f"  {split:<5} {c['samples']:>8} samples: {c['traversable']:>8} traversable, "
            f"{c['non_traversable']:>8} non-traversable, {c['invalid']:>6} invalid"
        )
    samples = ds.samples()
    for by, title in (("kind", "terrain type"), ("direction", "heading bin k")):
        lines.append(f"  by {title}:")
        for value, n, trav, bad in label_balance(samples, by):
            lines.append(
                f"    {value:<12} {n:>8} samples  {trav:6.1%} traversable  {bad:5.1%} invalid"
            )
    return "\n".join(lines)
