"""The uni-directional dataset on disk, and a reader for it.

Layout of a dataset folder::

    manifest.json        config, seed, package version, tiles (split, sha256), shards
                         (sha256, counts), counts per split and label -- written last
    plan.json            the resolved config, written first; a re-run must match it
    tiles/tile_NNNNN.npz heights, resolution, origin, kind_names, kind_map (the terrain)
    shards/*.parquet     one row per sample: where (tile, row, col, x, y, heading), what
                         happened (the raw outcome columns), label, terrain kind, split

Patches are cut from the tiles at training time; nothing derived from them is stored.

A :class:`Dataset` checks every shard and tile against the manifest's SHA-256 when it reads
it, so a corrupt file is an error instead of silently different samples. A file that passed is
remembered by (size, mtime_ns), in memory and in the user cache folder (never the dataset
folder, whose files are checksummed), so reading it again costs no hashing until it changes.
A damaged file (Parquet, npz, manifest) is an :class:`MtrmapError` that names it.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from scipy import ndimage

from mtrmap.config import from_dict
from mtrmap.errors import MtrmapError
from mtrmap.fsutil import atomic_path, atomic_write_bytes, save_npz, user_cache_dir
from mtrmap.grid import NUM_DIRECTIONS, ElevationMap
from mtrmap.robot import RobotSpec

MANIFEST, PLAN = "manifest.json", "plan.json"
DATASET_FORMAT = "mtrmap.dataset/1"
REGENERATE = (
    "re-run the same mtrmap simulate command (it regenerates missing shards and tiles), then "
    "check the whole dataset with mtrmap info --verify"
)
REDO = f"delete it and {REGENERATE}"
# What a damaged tile .npz raises in np.load or while reading its arrays: BadZipFile (truncated,
# not a zip, bad CRC), zlib.error (damaged deflate stream), ValueError (a bad .npy header, or
# data that would need pickle), EOFError (empty), KeyError (a missing array), OSError.
DAMAGED_NPZ_ERRORS = (zipfile.BadZipFile, zlib.error, ValueError, EOFError, KeyError, OSError)


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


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


def read_table(path: Path, data: bytes | None = None) -> dict[str, np.ndarray]:
    """A Parquet sample table as {column: array}, parsed from ``data`` when given (the bytes
    of ``path`` already read and checked). Unchecked by itself: a :class:`Dataset` checks
    shards against its manifest, and the simulator reads them before there is one."""
    source = pa.BufferReader(data) if data is not None else path
    try:
        table = pq.read_table(source)
    except (pa.ArrowException, OSError) as err:  # a bad footer, page header or magic
        raise MtrmapError(
            f"{path} is damaged or not a Parquet sample table ({type(err).__name__}: "
            f"{_first_line(err)}); {REDO}"
        ) from err
    return {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}


def _first_line(err: Exception) -> str:
    """The first line of a library's message (pyarrow's run over several)."""
    return str(err).strip().splitlines()[0] if str(err).strip() else "no detail"


@dataclass(frozen=True)
class TileRecord:
    """One tile of a dataset: its file, split and terrain, and its manifest SHA-256."""

    index: int
    name: str
    split: str
    path: Path
    sha256: str = ""


class Dataset:
    """Read access to a finished dataset folder.

    ``samples(split)`` returns the sample table as columns; ``tile(index)`` the elevation map
    and per-cell terrain kinds a sample's ``tile_index`` refers to. Both check the files they
    read against the manifest's checksums (:class:`VerifiedFiles`).
    """

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.manifest = read_manifest(self.root)
        self.tiles = [
            TileRecord(
                t["index"], t["name"], t["split"], self.root / "tiles" / t["file"], t["sha256"]
            )
            for t in self.manifest["tiles"]
        ]
        self.checked = VerifiedFiles(self.root)
        self._cache: dict[int, tuple[ElevationMap, np.ndarray, tuple[str, ...]]] = {}

    def robot(self):
        """The :class:`~mtrmap.robot.RobotSpec` the dataset was simulated with."""
        return from_dict(RobotSpec, self.manifest["config"]["sim"]["robot"], where="dataset robot")

    @property
    def unsimulated_splits(self) -> tuple[str, ...]:
        """Splits that have tiles but no shards (``mtrmap simulate --only-splits`` left them)."""
        simulated = {s["split"] for s in self.manifest["shards"]}
        return tuple(sorted({t.split for t in self.tiles} - simulated))

    def samples(self, split: str | None = None) -> dict[str, np.ndarray]:
        """All samples (of one split), columns concatenated over shards in manifest order."""
        shards = [s for s in self.manifest["shards"] if split is None or s["split"] == split]
        if not shards:
            if split in self.unsimulated_splits:
                raise MtrmapError(
                    f"{self.root} lists {split} tiles but holds no samples of them (a dataset of "
                    "some splits, e.g. from mtrmap simulate --only-splits); rerun mtrmap "
                    "simulate on the same --out without --only-splits to add them"
                )
            raise MtrmapError(f"{self.root} has no samples in split {split!r}")
        tables = [self._read_shard(s) for s in shards]
        self.checked.save()
        return {k: np.concatenate([t[k] for t in tables]) for k in tables[0]}

    def _read_shard(self, entry: dict) -> dict[str, np.ndarray]:
        path = self.root / "shards" / entry["file"]
        return read_table(path, self.checked.read(path, entry["sha256"]))

    def tile(self, index: int) -> tuple[ElevationMap, np.ndarray, tuple[str, ...]]:
        """(elevation, kind_map, kind_names) of tile ``index`` (cached)."""
        if index not in self._cache:
            record = self.tiles[index]
            data = self.checked.read(record.path, record.sha256)
            self.checked.save(at_least=32)  # tiles come one by one: not a write for each
            self._cache[index] = load_dataset_tile(record.path, data)
        return self._cache[index]

    def verify(self) -> None:
        """Check every file against the manifest's checksums, hashing each one again."""
        entries = [("tiles", t) for t in self.manifest["tiles"]]
        entries += [("shards", s) for s in self.manifest["shards"]]
        for folder, entry in entries:
            self.checked.read(self.root / folder / entry["file"], entry["sha256"], trust=False)
        self.checked.save()


def read_manifest(root: Path) -> dict:
    """The manifest of dataset folder ``root``; a missing or damaged one is a clear error."""
    path = root / MANIFEST
    if not path.is_file():
        hint = (
            " (simulation unfinished: re-run the same command)" if (root / PLAN).is_file() else ""
        )
        raise MtrmapError(f"{root} is not a finished mtrmap dataset: no {MANIFEST}{hint}")
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise MtrmapError(
            f"{path} is damaged ({err}); re-run the same mtrmap simulate command to write it "
            "again (finished shards are kept)"
        ) from err
    if not isinstance(manifest, dict) or not all(
        isinstance(manifest.get(k), list) for k in ("tiles", "shards")
    ):
        raise MtrmapError(f"{path} is not an mtrmap dataset manifest (no tiles and shards lists)")
    return manifest


class VerifiedFiles:
    """The files of a dataset found to match their manifest SHA-256, each remembered with the
    (size, mtime_ns) it had then: a file that changed since is hashed again.

    Kept in memory and in the user cache folder (``user_cache_dir()/dataset_checks``), one
    JSON file per dataset folder, so a new process does not hash a large dataset again. An
    unreadable or unwritable cache only means hashing again.
    """

    def __init__(self, root: Path):
        self.root = Path(root)
        digest = hashlib.sha256(str(self.root.resolve()).encode()).hexdigest()[:32]
        self.cache_path = user_cache_dir() / "dataset_checks" / f"{digest}.json"
        self.passed: dict[str, list] = self._load()  # {relative path: [size, mtime_ns, sha]}
        self._unsaved = 0

    def _load(self) -> dict[str, list]:
        try:
            passed = json.loads(self.cache_path.read_text())
        except (OSError, ValueError):
            return {}
        return passed if isinstance(passed, dict) else {}

    def read(self, path: Path, sha256: str, trust: bool = True) -> bytes | None:
        """The bytes of ``path`` once they match ``sha256``; None, without reading it, when
        it passed before and has not changed since (``trust``). A mismatch is an error."""
        key, stamp = path.relative_to(self.root).as_posix(), [*_stamp(path), sha256]
        if trust and self.passed.get(key) == stamp:
            return None
        try:
            data = path.read_bytes()  # stat first: a change while reading shows up next time
        except OSError as err:
            raise MtrmapError(f"{path} cannot be read ({err})") from err
        got = sha256_bytes(data)
        if got != sha256:
            raise MtrmapError(
                f"{path} does not match its checksum in the manifest (sha256 {got[:16]}..., "
                f"manifest {sha256[:16]}...): it is corrupt or was changed; {REDO}"
            )
        self.passed[key] = stamp
        self._unsaved += 1
        return data

    def save(self, at_least: int = 1) -> None:
        """Persist what passed since the last save, once that is ``at_least`` files (best
        effort: what is not saved is only hashed again by the next reader)."""
        if self._unsaved < at_least:
            return
        try:
            atomic_write_bytes(self.cache_path, json.dumps(self.passed).encode())
        except OSError:
            pass  # a read-only home: check again next time
        self._unsaved = 0


def _stamp(path: Path) -> tuple[int, int]:
    """(size in bytes, mtime in ns) of a file the manifest lists; missing is a clear error."""
    try:
        st = path.stat()
    except FileNotFoundError as err:
        raise MtrmapError(f"{path} is missing, but the manifest lists it; {REGENERATE}") from err
    return st.st_size, st.st_mtime_ns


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


def load_dataset_tile(
    path: Path, data: bytes | None = None
) -> tuple[ElevationMap, np.ndarray, tuple[str, ...]]:
    """(elevation, kind_map, kind_names) of a tile ``.npz``, parsed from ``data`` when given
    (the bytes of ``path`` already read and checked); a damaged file is a clear error."""
    try:
        with np.load(io.BytesIO(data) if data is not None else path, allow_pickle=False) as f:
            heights, resolution, origin = f["heights"], float(f["resolution"]), f["origin"]
            kind_map, kind_names = f["kind_map"], tuple(str(k) for k in f["kind_names"])
    except DAMAGED_NPZ_ERRORS as err:
        raise MtrmapError(
            f"{path} is damaged or not an mtrmap tile ({type(err).__name__}: {err}); delete it "
            "and re-run the command that wrote it (mtrmap terrain, or for a dataset's tiles/ "
            "the same mtrmap simulate command)"
        ) from err
    return ElevationMap.from_array(heights, resolution, tuple(origin)), kind_map, kind_names


def cells_near_kinds(
    kind_map: np.ndarray,
    names: tuple[str, ...],
    kinds: tuple[str, ...],
    reach_m: float,
    resolution: float,
) -> np.ndarray:
    """(H, W) bool: the cell is within ``reach_m`` of a cell whose kind (``kind_map`` codes
    into ``names``) is one of ``kinds``, itself included."""
    held = np.isin(kind_map, [i for i, name in enumerate(names) if name in kinds])
    if not held.any() or held.all():
        return held
    return ndimage.distance_transform_edt(~held) * resolution <= reach_m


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


PATTERNS = ("none", "all", "one axis", "other", "invalid")


def direction_patterns(samples: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(pattern, kind) of every cell that has exactly one sample in each of the 8 heading bins.

    A sample is one (cell, heading); a cell is (tile_index, row, col). Val / test cells are
    simulated at all 8 bin headings, so they all count; a train cell has one random heading
    and almost never does. ``pattern`` indexes :data:`PATTERNS`: ``invalid`` if any of its 8
    labels is invalid, else ``none`` (traversable at no heading), ``all`` (at all 8), ``one
    axis`` (at exactly the two headings k and k + 4 for one k: the lengthwise-only cell of a
    narrow path), ``other`` (any other set of 1 to 7 headings).
    """
    rows, cols = samples["row"].astype(np.int64), samples["col"].astype(np.int64)
    tiles = samples["tile_index"].astype(np.int64)
    key = (tiles * (rows.max() + 1) + rows) * (cols.max() + 1) + cols
    cells, first, inverse, counts = np.unique(
        key, return_index=True, return_inverse=True, return_counts=True
    )
    labels = np.full((cells.size, NUM_DIRECTIONS), -2, np.int64)  # -2: no sample at that bin
    labels[inverse, samples["direction"].astype(np.int64) % NUM_DIRECTIONS] = samples["label"]
    keep = (counts == NUM_DIRECTIONS) & (labels != -2).all(axis=1)
    labels, kinds = labels[keep], samples["kind"][first[keep]]
    trav = labels == 1
    n_trav = trav.sum(axis=1)
    opposite = np.roll(trav, -NUM_DIRECTIONS // 2, axis=1)  # [:, k] is heading k + 4
    one_axis = (n_trav == 2) & (trav == opposite).all(axis=1)
    pattern = np.select(
        [(labels == -1).any(axis=1), n_trav == 0, n_trav == NUM_DIRECTIONS, one_axis],
        [4, 0, 1, 2],
        default=3,
    )
    return pattern, kinds


def pattern_balance(samples: dict[str, np.ndarray]) -> list[tuple[str, int, np.ndarray]]:
    """(kind, cells, fraction of each of :data:`PATTERNS`) over all kinds ("(all)") and per
    kind, for the cells :func:`direction_patterns` counts; empty if there are none."""
    pattern, kinds = direction_patterns(samples)
    if not pattern.size:
        return []
    groups = [("(all)", np.ones(pattern.size, bool))]
    groups += [(str(k), kinds == k) for k in sorted(set(kinds.tolist()))]
    return [
        (name, int(sel.sum()), np.bincount(pattern[sel], minlength=len(PATTERNS)) / sel.sum())
        for name, sel in groups
    ]


def describe(ds: Dataset) -> str:
    """A text report: counts per split and label, label balance per terrain type and heading,
    and the 8-direction patterns of the cells sampled at all 8 headings (per terrain type)."""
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
                f"    {value:<18} {n:>8} samples  {trav:6.1%} traversable  {bad:5.1%} invalid"
            )
    return "\n".join([*lines, *_describe_patterns(samples)])


def _describe_patterns(samples: dict[str, np.ndarray]) -> list[str]:
    rows = pattern_balance(samples)
    if not rows:
        return ["  by 8-direction pattern: no cell has a sample at each of the 8 headings"]
    lines = [
        "  by 8-direction pattern (cells with one sample at each of the 8 bin headings: the val / "
        "test cells),",
        "  traversable at no heading, all 8, only k and k + 4 (one axis), any other 1-7; "
        "invalid: any of the 8 is:",
        f"    {'kind':<18} {'cells':>7}" + "".join(f" {p:>9}" for p in PATTERNS),
    ]
    for name, n, frac in rows:
        lines.append(f"    {name:<18} {n:>7}" + "".join(f" {f:>9.1%}" for f in frac))
    return lines
