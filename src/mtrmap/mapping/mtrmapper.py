"""MTrMap generation with the student: an elevation map in, 8 directional maps out.

    mapper = MTrMapper.from_checkpoint("runs/student/best")   # or .from_pretrained()
    mtr = mapper(elevation_map)                              # MTrMap, trav (8, H, W)

The unknown policy depends on the student:

- A student with the unknown-mask input (``mask_input``, the shipped v0.3 and v0.5) reads NaN
  heights as unknown. A cell and heading gets P(traversable) when at least ``observed_threshold``
  (default 0.5) of the robot's footprint there was observed (:mod:`mtrmap.data.observed`),
  else NaN; the map is padded with unknown cells, so this covers the map edge too. The
  result carries the observed fraction (``observed``, (8, H, W)). Where part of the footprint
  is unseen, the output is made conservative: ``unseen_penalty`` logits are taken off per
  unseen share (P -> sigmoid(logit P - penalty * (1 - observed))), the value the checkpoint
  carries (fitted on validation lidar maps so that they are no more often falsely
  traversable than the clean terrain, ``evaluation/calibrate.py``); complete maps are
  unchanged away from their edge.
- A clean-map student (the paper's input): a cell is NaN if any input cell of its 45 x 45
  receptive field is unknown, or if it is within 22 cells of the map edge.

``fill_holes_cells`` fills small holes (connected unknown regions up to that many cells) with
their nearest known heights before inference, and the result's ``filled`` layer marks them
(filled cells do not count as observed).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage

from mtrmap.data.observed import DEFAULT_OBSERVED_THRESHOLD, map_observed
from mtrmap.errors import MtrmapError, missing_extra
from mtrmap.fsutil import save_npz
from mtrmap.grid import DIRECTION_NAMES, HEADINGS_RAD, ElevationMap, MTrMap
from mtrmap.hardware import native_bf16
from mtrmap.mapping.inference import (
    InferenceEngine,
    OnnxEngine,
    TorchEngine,
    bf16_is_fast,
    torch_installed,
)
from mtrmap.mapping.onnx_runtime import onnx_session
from mtrmap.memory import available_memory_bytes, format_bytes
from mtrmap.models.checkpoint import read_meta
from mtrmap.models.outputs import RECEPTIVE_FIELD, traversable_probability
from mtrmap.pretrained import pretrained_student
from mtrmap.robots import model_robot

if TYPE_CHECKING:  # PyTorch is for the torch engine only: the runtime install maps without it
    import torch

HALF = RECEPTIVE_FIELD // 2  # the shipped student's; a mapper's own is MTrMapper.half

# A large map is run through the network in blocks of this many output cells a side (each with
# its 22-cell halo), so the network's activations stay ~0.3 GB whatever the map's size; the
# result is the same as one pass (the network is fully convolutional).
BLOCK_CELLS = 1024
# Bytes per map cell that mapping holds beyond the network: the raw and the masked (8, H, W)
# float32 outputs, the filled heights, the unknown masks and their filter, hole filling's
# nearest-cell indices, and the compressed .npz being written (measured with /usr/bin/time:
# 125 on a 4000^2 map with --fill-holes, peak RSS less that of a 500^2 map).
BYTES_PER_CELL = 220  # + the (8, H, W) float32 observed fraction of mask-input students
BLOCK_BYTES = 400 * 2**20  # the network's activations on one block, with headroom


@dataclass(frozen=True)
class MapResult:
    """An MTrMap plus which cells had their heights filled in (bool (H, W))."""

    mtrmap: MTrMap
    filled: np.ndarray


def fill_small_holes(heights: np.ndarray, max_cells: int) -> tuple[np.ndarray, np.ndarray]:
    """Heights with NaN regions of at most ``max_cells`` cells set to their nearest known
    neighbour, and the (H, W) bool mask of filled cells."""
    unknown = np.isnan(heights)
    filled = np.zeros_like(unknown)
    if max_cells <= 0 or not unknown.any() or unknown.all():
        return heights, filled
    labels, n = ndimage.label(unknown)
    sizes = ndimage.sum(unknown, labels, index=np.arange(1, n + 1))
    small = np.isin(labels, np.nonzero(sizes <= max_cells)[0] + 1)
    _, (rows, cols) = ndimage.distance_transform_edt(unknown, return_indices=True)
    out = heights.copy()
    out[small] = heights[rows[small], cols[small]]
    return out, small


def fill_unknown(heights: np.ndarray) -> np.ndarray:
    """NaN heights set to the mean known height, so the network can run; every output an
    unknown cell reaches is masked by the unknown policy, so the value never shows."""
    unknown = np.isnan(heights)
    return np.where(unknown, np.nanmean(heights), heights) if unknown.any() else heights


def receptive_field_unknown(unknown: np.ndarray, size: int = RECEPTIVE_FIELD) -> np.ndarray:
    """(H, W) bool: cells whose ``size`` x ``size`` window (the student's receptive field)
    touches an unknown cell or the map edge."""
    half = size // 2
    padded = np.pad(unknown.astype(np.float32), half, constant_values=1.0)
    counts = ndimage.uniform_filter(padded, size, mode="constant")[half:-half, half:-half]
    return counts > 0.5 / size**2


def model_receptive_field(meta: dict) -> int:
    """The receptive field (cells) of the student a checkpoint's ``meta`` describes: its
    ``receptive_field`` (written by distillation), or 45 for students made before another
    was possible."""
    return int(meta.get("receptive_field", RECEPTIVE_FIELD))


def checkpoint_unseen_penalty(meta: dict) -> float:
    """The unseen penalty (logits per unseen share of the footprint) a student checkpoint's
    ``meta`` carries; 0 for one without."""
    return float(meta.get("unseen_penalty", {}).get("value", 0.0))


def check_memory(shape: tuple[int, int]) -> None:
    """Refuse a map whose MTrMap would not fit in the memory this process can still use
    (:func:`~mtrmap.memory.available_memory_bytes`), before allocating any of it."""
    need = shape[0] * shape[1] * BYTES_PER_CELL + BLOCK_BYTES
    free = available_memory_bytes()
    if free is not None and need > free:
        raise MtrmapError(
            f"the MTrMap of a {shape[1]} x {shape[0]}-cell map needs about "
            f"{format_bytes(need)} of memory and {format_bytes(free)} is available: crop the "
            "map to the area the robot drives in (ElevationMap.crop_world), map it in parts, "
            "or use a coarser --resample"
        )


class MTrMapper:
    """Load a student once, generate MTrMaps many times.

    A mapper is an inference engine (:class:`~mtrmap.mapping.inference.InferenceEngine`:
    PyTorch or ONNX Runtime) plus the policy around it: the unknown handling, calibration,
    blocks and memory checks, the same for every engine. Build one with :meth:`from_pretrained`
    or :meth:`from_checkpoint`, then call it on maps.

    Thread count (``threads`` of the constructors; 0 = whatever the process uses): a mapper
    never changes the process's count. The torch engine sets it only while a map is computed
    and restores it afterwards; with ONNX Runtime it is the session's own setting.
    """

    def __init__(
        self,
        engine: InferenceEngine,
        resolution: float,
        model_id: str = "",
        *,
        mask_input: bool = False,
        temperature: float = 1.0,
        footprint_m: tuple[float, float],
        observed_threshold: float = DEFAULT_OBSERVED_THRESHOLD,
        unseen_penalty: float = 0.0,
        receptive_field: int = RECEPTIVE_FIELD,
    ):
        if receptive_field < 3 or receptive_field % 2 == 0:
            raise MtrmapError(f"receptive_field must be an odd number >= 3, got {receptive_field}")
        if not 0 <= observed_threshold <= 1:
            raise MtrmapError(f"observed_threshold must be in [0, 1], got {observed_threshold}")
        if not (np.isfinite(unseen_penalty) and unseen_penalty >= 0):
            raise MtrmapError(f"unseen_penalty must be a finite logit >= 0, got {unseen_penalty}")
        self._engine = engine
        self._resolution, self._model_id = float(resolution), model_id
        self._mask_input, self._footprint_m = bool(mask_input), tuple(footprint_m)
        self._observed_threshold = float(observed_threshold)
        self._temperature = float(temperature)  # P = sigmoid(logit difference / temperature)
        self._unseen_penalty = float(unseen_penalty)  # logits per unseen share of the footprint
        self.receptive_field = int(receptive_field)  # cells: the square an output reads

    # --- what a mapper is (read-only) ----------------------------------------------------

    @property
    def half(self) -> int:
        """Cells an output is from its input's edge: half the receptive field."""
        return self.receptive_field // 2

    @property
    def backend(self) -> str:
        """The engine: "torch" or "onnx"."""
        return self._engine.name

    @property
    def precision(self) -> str:
        """The engine's arithmetic: "fp32" or "bf16"."""
        return self._engine.precision

    @property
    def resolution(self) -> float:
        """Cell size the student was trained at (metres); maps must have it."""
        return self._resolution

    @property
    def model_id(self) -> str:
        return self._model_id

    @property
    def mask_input(self) -> bool:
        """Whether the student reads the unknown mask (the footprint policy) or clean maps."""
        return self._mask_input

    @property
    def unseen_penalty(self) -> float:
        return self._unseen_penalty

    @classmethod
    def from_checkpoint(
        cls,
        path: str | Path,
        device: str = "cpu",
        backend: str | None = None,
        threads: int = 0,
        precision: str = "auto",
        providers: tuple[str, ...] | None = None,
        observed_threshold: float = DEFAULT_OBSERVED_THRESHOLD,
        unseen_penalty: float | None = None,
    ) -> MTrMapper:
        """A mapper for a student checkpoint.

        Args:
            backend: None (default): "torch" where PyTorch is installed, else "onnx";
                "torch"; "onnx" (ONNX Runtime, fp32); or "auto": the fastest backend and
                precision that agree with PyTorch fp32 on this machine, measured once and
                cached (``mtrmap.mapping.backend``); with a precision other than "auto" it
                means PyTorch at that precision.
            threads: CPU threads for inference (0 = the process's setting); see the class
                docstring: it is never changed for the whole process.
            precision: "fp32", "bf16" (torch backend: bf16 convolutions, fp32 encoding) or
                "auto": bf16 where the hardware runs it natively (AMX / AVX-512 BF16 CPUs,
                CUDA), else fp32. bf16 scored the same test accuracy as fp32 (README).
            providers: ONNX Runtime execution providers, in order of preference (default CPU);
                giving them means the ONNX backend.
            observed_threshold: mask-input students: the share of the robot's footprint that
                must be observed for an output (module docstring).
            unseen_penalty: mask-input students: logits taken off per unseen share of the
                footprint (module docstring); None: the checkpoint's (``unseen_penalty``,
                fitted by ``evaluation/calibrate.py``), else 0.

        Without PyTorch (the runtime install) "auto" is ONNX Runtime, and "torch" is an error
        that names the extra to install.
        """
        if precision not in ("auto", "fp32", "bf16"):
            raise MtrmapError(f"precision must be auto, fp32 or bf16, got {precision!r}")
        path = Path(path)
        meta = read_meta(path)
        if meta.get("kind") != "student":
            raise MtrmapError(
                f"{path} is a {meta.get('kind')!r} checkpoint; mapping needs a student"
            )
        backend, precision = cls._resolve_backend(path, device, backend, threads, precision)
        if providers and backend != "onnx":
            raise MtrmapError("ONNX Runtime providers need the onnx backend (--backend onnx)")
        model_id = f"{path.name}:{meta.get('teacher_sha256', '')[:8]}"
        robot = model_robot(meta, str(path)).robot
        policy = {
            "mask_input": bool(meta.get("model", {}).get("mask_input", False)),
            "footprint_m": (robot.length_m, robot.width_m),
            "observed_threshold": observed_threshold,
            "temperature": float(meta.get("temperature", {}).get("value", 1.0)),
            "unseen_penalty": float(
                checkpoint_unseen_penalty(meta) if unseen_penalty is None else unseen_penalty
            ),
            "receptive_field": model_receptive_field(meta),
        }
        if backend == "onnx":
            engine = OnnxEngine(onnx_session(path, threads=threads, providers=providers))
        else:
            from mtrmap.models.registry import load_model

            if precision == "auto":
                precision = "bf16" if bf16_is_fast(device) else "fp32"
            engine = TorchEngine(load_model(path, device), str(device), precision, threads)
        return cls(engine, meta["resolution"], model_id, **policy)

    @classmethod
    def from_model(
        cls,
        model: torch.nn.Module,
        resolution: float,
        device: str = "cpu",
        precision: str = "fp32",
        threads: int = 0,
        *,
        footprint_m: tuple[float, float],
        **policy,
    ) -> MTrMapper:
        """A mapper for a student network in memory (one being trained, or built in a test),
        on the torch engine, for a robot of ``footprint_m`` (length, width; m); ``policy``: the
        constructor's other keywords (``mask_input``, ...); the receptive field is the
        network's own."""
        cfg = getattr(model, "cfg", None)
        if cfg is not None and hasattr(cfg, "receptive_field"):
            policy.setdefault("receptive_field", cfg.receptive_field)
        engine = TorchEngine(model, str(device), precision, threads)
        return cls(engine, resolution, footprint_m=footprint_m, **policy)

    @classmethod
    def _resolve_backend(
        cls, path: Path, device: str, backend: str | None, threads: int, precision: str
    ) -> tuple[str, str]:
        """(backend, precision) to map with: "auto" measured (or ONNX without PyTorch)."""
        if backend is None:
            backend = "torch" if torch_installed() else "onnx"
        if backend not in ("auto", "torch", "onnx"):
            raise MtrmapError(f"unknown backend {backend!r}; use torch, onnx or auto")
        if not torch_installed():
            if backend == "torch" or precision == "bf16" or device != "cpu":
                raise missing_extra("torch", "train")
            return "onnx", "fp32"  # the runtime install: ONNX Runtime is its only backend
        if backend == "auto" and precision == "auto":
            from mtrmap.mapping.backend import choose_backend

            choice = choose_backend(path, device, threads, lambda: cls._candidates(path, threads))
            return choice.backend, choice.precision
        if backend == "auto":  # a precision was asked for: only PyTorch has both
            return "torch", precision
        return backend, precision

    @classmethod
    def _candidates(cls, path: Path, threads: int) -> dict[str, MTrMapper]:
        """The CPU mappers ``backend="auto"`` chooses from: torch fp32, torch bf16 where bf16
        is native, ONNX Runtime where installed; all timed with the same thread count."""
        import torch

        threads = threads or torch.get_num_threads()
        out = {"torch-fp32": cls.from_checkpoint(path, "cpu", "torch", threads, "fp32")}
        if native_bf16():
            out["torch-bf16"] = cls.from_checkpoint(path, "cpu", "torch", threads, "bf16")
        try:
            out["onnx-fp32"] = cls.from_checkpoint(path, "cpu", "onnx", threads)
        except MtrmapError:
            pass  # ONNX Runtime not installed: not a candidate
        return out

    @classmethod
    def from_pretrained(
        cls,
        device: str = "cpu",
        backend: str | None = None,
        threads: int = 0,
        precision: str = "auto",
        observed_threshold: float = DEFAULT_OBSERVED_THRESHOLD,
        unseen_penalty: float | None = None,
    ) -> MTrMapper:
        """The student shipped with mtrmap (see the model card)."""
        return cls.from_checkpoint(
            pretrained_student(),
            device,
            backend,
            threads,
            precision,
            observed_threshold=observed_threshold,
            unseen_penalty=unseen_penalty,
        )

    def logits(self, heights: np.ndarray) -> np.ndarray:
        """(16, H - 44, W - 44) logits of an (H, W) height array (NaN-free unless the student
        reads the unknown mask), from the engine; may be a strided view."""
        return self._engine.logits(np.ascontiguousarray(heights[None], np.float32))

    def probabilities(self, heights: np.ndarray, shift: np.ndarray | None = None) -> np.ndarray:
        """(8, H - 44, W - 44) P(traversable) of an (H, W) height array (as :meth:`logits`),
        ``shift`` (8, H - 44, W - 44) logits taken off first (or None)."""
        return traversable_probability(self.logits(heights), self._temperature, shift)

    def check(self, emap: ElevationMap) -> None:
        if abs(emap.resolution - self._resolution) > 1e-6 * self._resolution:
            raise MtrmapError(
                f"the map has {emap.resolution:g} m cells but the model was trained at "
                f"{self._resolution:g} m: resample it first (ElevationMap.resample, --resample "
                f"{self._resolution:g})"
            )
        rf = self.receptive_field
        if min(emap.shape) < rf:
            raise MtrmapError(
                f"the map is {emap.shape[1]} x {emap.shape[0]} cells; the model needs at least "
                f"{rf} x {rf} (its receptive field)"
            )
        if not emap.valid.any():
            raise MtrmapError("the map has no known heights (all NaN)")

    def map(self, emap: ElevationMap, fill_holes_cells: int = 0) -> MapResult:
        """The MTrMap of ``emap`` (same grid), NaN where unknown; see the module docstring.

        Raises:
            MtrmapError: a map the model cannot read (cell size, too small, no known heights),
                or one too large for the memory left (:func:`check_memory`).
        """
        self.check(emap)
        check_memory(emap.shape)
        try:
            heights, filled = fill_small_holes(emap.heights, fill_holes_cells)
            unknown = np.isnan(heights)
            if not self._mask_input:
                return self._result(emap, self._raw(heights), unknown, filled)
            # the unseen penalty is applied to the logits, before the sigmoid: one pass
            observed = self._observed(unknown | filled)
            shift = None
            if self._unseen_penalty:
                shift = np.float32(self._unseen_penalty) * (np.float32(1) - observed)
            raw = self._raw(heights, shift)
            return self._result(emap, raw, unknown, filled, observed=observed, penalised=True)
        except MemoryError as err:  # another process took the memory the estimate counted on
            raise MtrmapError(
                f"ran out of memory mapping a {emap.shape[1]} x {emap.shape[0]}-cell map; crop "
                "it or free memory"
            ) from err

    def _raw(self, heights: np.ndarray, shift: np.ndarray | None = None) -> np.ndarray:
        """(8, H, W) network output of (H, W) heights in blocks of :data:`BLOCK_CELLS`.

        A mask-input student reads unknown cells as such and the map is padded with unknown
        cells, so every cell has an output (``shift``: (8, H, W) logits taken off, or None); a
        clean-map student gets unknown heights filled (:func:`fill_unknown`) and leaves the
        22-cell edge NaN."""
        h = self.half
        if self._mask_input:
            padded = np.pad(heights.astype(np.float32), h, constant_values=np.nan)
            return self._blocks(padded, shift)
        out = np.full((8, *heights.shape), np.nan, np.float32)
        out[:, h:-h, h:-h] = self._blocks(fill_unknown(heights))
        return out

    def _blocks(self, heights: np.ndarray, shift: np.ndarray | None = None) -> np.ndarray:
        """(8, H - 44, W - 44) network output of the cells 22 or more from the edge of (H, W)
        heights; ``shift`` (8, H - 44, W - 44) logits taken off, or None. A map of one block is
        one pass, written nowhere else."""
        h = self.half
        rows, cols = heights.shape[0] - 2 * h, heights.shape[1] - 2 * h
        if rows <= BLOCK_CELLS and cols <= BLOCK_CELLS:
            return self._probabilities_or_memory_error(heights, shift)
        out = np.empty((8, rows, cols), np.float32)
        for r0 in range(0, rows, BLOCK_CELLS):
            r1 = min(r0 + BLOCK_CELLS, rows)
            for c0 in range(0, cols, BLOCK_CELLS):
                c1 = min(c0 + BLOCK_CELLS, cols)
                block = heights[r0 : r1 + 2 * h, c0 : c1 + 2 * h]
                part = None if shift is None else shift[:, r0:r1, c0:c1]
                out[:, r0:r1, c0:c1] = self._probabilities_or_memory_error(block, part)
        return out

    def _probabilities_or_memory_error(self, heights: np.ndarray, shift=None) -> np.ndarray:
        """:meth:`probabilities`, with an allocator failure of torch or ONNX Runtime raised as
        the MemoryError it is (they raise RuntimeError / their own errors)."""
        try:
            return self.probabilities(heights, shift)
        except RuntimeError as err:
            text = str(err)
            if "alloc" in text.lower() or "out of memory" in text.lower():
                raise MemoryError(text) from err
            raise

    def _result(
        self,
        emap: ElevationMap,
        raw: np.ndarray,
        unknown: np.ndarray,
        filled: np.ndarray,
        hidden: np.ndarray | None = None,
        observed: np.ndarray | None = None,
        penalised: bool = False,
    ) -> MapResult:
        """The MapResult of ``emap`` from the network's (8, H, W) output ``raw`` under the
        unknown policy (module docstring). ``unknown``: (H, W) cells without a height the
        network read; ``hidden``: the clean-map policy's mask, ``observed``: the mask-input
        policy's (8, H, W) shares, when the caller has them already; ``penalised``: ``raw``
        has the unseen penalty already (:meth:`map` applies it to the logits).
        """
        trav = raw if penalised else raw.copy()
        if self._mask_input:
            if observed is None:
                observed = self._observed(unknown | filled)
            if self._unseen_penalty and not penalised:
                penalise_unseen(trav, observed, self._unseen_penalty)
            trav[observed < self._observed_threshold] = np.nan
        elif unknown.any():
            if hidden is None:
                hidden = receptive_field_unknown(unknown, self.receptive_field)
            trav[:, hidden] = np.nan
        mtr = MTrMap(
            resolution=emap.resolution,
            origin=emap.origin,
            frame_id=emap.frame_id,
            trav=trav,
            model_id=self._model_id,
            observed=observed,
        )
        return MapResult(mtr, filled)

    def _observed(self, unobserved: np.ndarray) -> np.ndarray:
        """(8, H, W) observed share of the robot's footprint per cell and heading, from the
        (H, W) cells without an observed height (:func:`~mtrmap.data.observed.map_observed`,
        in blocks of :data:`BLOCK_CELLS`)."""
        return map_observed(unobserved, self._resolution, *self._footprint_m, BLOCK_CELLS)

    def __call__(self, emap: ElevationMap, fill_holes_cells: int = 0) -> MTrMap:
        """The MTrMap of ``emap``: ``self.map(emap, fill_holes_cells).mtrmap``.

        :meth:`map` returns a :class:`MapResult` because hole filling adds a layer the MTrMap
        does not hold (which cells were filled rather than observed; ``mtrmap map`` saves it);
        a caller who needs only the directional maps calls the mapper."""
        return self.map(emap, fill_holes_cells).mtrmap


def penalise_unseen(trav: np.ndarray, observed: np.ndarray, penalty: float) -> None:
    """In place: P -> sigmoid(logit(P) - penalty * (1 - observed)) where part of the footprint
    was not seen (trav, observed: (8, H, W) float32; NaN stays NaN, fully seen cells stay as
    they are). :meth:`MTrMapper.map` does the same on the logits, for less."""
    with np.errstate(divide="ignore", over="ignore"):  # P near 0 or 1: logit and exp saturate
        z = np.log(trav)
        z -= np.log1p(-trav)
        z -= np.float32(penalty) * (np.float32(1) - observed)
        np.negative(z, out=z)
        np.exp(z, out=z)  # inf where P -> 0, and 1 / (1 + inf) = 0
        z += 1
        np.reciprocal(z, out=z)
    np.copyto(trav, z, where=observed < 1)


def save_mtrmap(result: MapResult, path: str | Path) -> None:
    """Write OUT.npz: trav (8, H, W), resolution, origin, headings_rad, channel names, model_id,
    filled (H, W), and observed (8, H, W) where the mapper's policy gives it."""
    m = result.mtrmap
    save_npz(
        path,
        {
            "trav": m.trav,
            "resolution": np.float64(m.resolution),
            "origin": np.asarray(m.origin, np.float64),
            "headings_rad": HEADINGS_RAD,
            "channels": np.array(DIRECTION_NAMES),
            "model_id": np.array(m.model_id),
            "frame_id": np.array(m.frame_id),
            "filled": result.filled,
            **({} if m.observed is None else {"observed": m.observed}),
        },
    )
