"""Do the simulated labels depend on the machine, or on the MuJoCo version, that made them?

    python benchmarks/label_agreement.py run [--samples-per-kind 120] [--tag TAG] [--out DIR]
    python benchmarks/label_agreement.py compare [DIR] [--json OUT.json]

``run`` simulates one fixed plan with the release preset's simulation settings (4 ms, 2 ms
near the five edge-rich kinds): a tile of every registered terrain kind (seed 1, two blocks of
that kind) with ``--samples-per-kind`` random samples each, and the behaviour scenes of
``benchmarks/behaviour.py`` at the 8 headings. It writes ``DIR/TAG.npz`` (every sample's key,
label and raw outcome) and ``DIR/TAG.json`` (the CPU and its ISA, the MuJoCo and numpy
versions, numpy's disabled CPU features, the labels' SHA-256). The tag defaults to the CPU
kind and the MuJoCo version, so a run on each kind of machine adds one set.

``compare`` reads every set in DIR and reports, for each pair: the share of identical labels
and of bit-identical raw outcomes, the differing samples by terrain kind, and how close each
differing sample lies to the label rule that decides it (its smallest relative margin to a
threshold: settle tilt and displacement, the pass time, the drive's tilt and lateral offset).

Variants a single machine can add: ``NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL AVX512_SPR"``
makes numpy take the AVX2 code paths an AVX2-only CPU takes (the tag records it), and a
``PYTHONPATH`` holding another MuJoCo wheel measures what a MuJoCo release changes.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import os
import platform
import sys
import tempfile
import time
from itertools import combinations
from pathlib import Path

import mujoco
import numpy as np

from mtrmap.config import from_dict
from mtrmap.data import Dataset
from mtrmap.evaluation.behaviour import behaviour_scenes
from mtrmap.grid import HEADINGS_RAD
from mtrmap.hardware import isa_features, machine_summary
from mtrmap.labels import LabelThresholds
from mtrmap.presets import stage
from mtrmap.sim.batch import SimulateConfig, simulate_dataset
from mtrmap.sim.poses import simulate_poses
from mtrmap.sim.rollout import OUTCOME_FIELDS
from mtrmap.sim.sampling import PlanConfig
from mtrmap.terrain import probes as probe_terrains
from mtrmap.terrain.batch import write_tiles
from mtrmap.terrain.tile import TileConfig

DEFAULT_DIR = Path(__file__).resolve().parents[1] / "docs" / "bench" / "labels"
FLOAT_FIELDS = tuple(f for f in OUTCOME_FIELDS if f not in ("invalid", "reason"))
TILE_SEED = 1  # not the seed of any training run's tiles (those use 0)


def release_simulation(samples: int) -> SimulateConfig:
    """The release preset's simulation settings, ``samples`` training-style samples (random
    cells, continuous headings) on every tile."""
    cfg = from_dict(SimulateConfig, stage("release", "simulate"), where="release preset")
    return dataclasses.replace(cfg, plan=PlanConfig(samples=samples, force_split="train"))


def simulate_kinds(tmp: Path, per_kind: int, workers: int) -> dict[str, np.ndarray]:
    """Columns ``key``, ``kind``, ``label`` and the raw outcomes, one tile per terrain kind."""
    parts = []
    for kind in TileConfig().kind_names:
        tile = TileConfig(kinds=(kind,), blocks=2)
        write_tiles(tmp / kind / "tiles", tile, 1, TILE_SEED, workers)
        cfg = release_simulation(per_kind)
        simulate_dataset(tmp / kind / "tiles", tmp / kind / "data", cfg, workers=workers)
        s = Dataset(tmp / kind / "data").samples()
        n = len(s["label"])
        part = {f: np.asarray(s[f], np.float64) for f in FLOAT_FIELDS}
        part["invalid"] = np.asarray(s["invalid"], bool)
        part["label"] = np.asarray(s["label"], np.int8)
        part["kind"] = np.full(n, kind)
        part["key"] = np.array([f"{kind}/{i}" for i in range(n)])
        parts.append(part)
        print(f"  {kind:<20} {n} samples", flush=True)
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def simulate_scenes() -> dict[str, np.ndarray]:
    """The behaviour scenes' centre cells at the 8 headings (release physics)."""
    sim = release_simulation(1).sim
    rows = []
    for name, emap in behaviour_scenes().items():
        x, y = emap.cell_to_world(*probe_terrains.centre_cell(emap))
        poses = [(float(x), float(y), math.degrees(h)) for h in HEADINGS_RAD]
        for k, (outcome, label) in enumerate(simulate_poses(emap, poses, sim, LabelThresholds())):
            rows.append((f"scene:{name}/k{k}", label, outcome.as_dict()))
    out = {f: np.array([r[2][f] for r in rows], np.float64) for f in FLOAT_FIELDS}
    out["invalid"] = np.array([r[2]["invalid"] for r in rows], bool)
    out["label"] = np.array([r[1] for r in rows], np.int8)
    out["kind"] = np.full(len(rows), "behaviour scene")
    out["key"] = np.array([r[0] for r in rows])
    return out


def default_tag() -> str:
    isa = isa_features()
    best = next(
        (n for n in ("AMX-BF16", "AVX-512 BF16", "AVX-512F", "AVX2") if isa.get(n)), "noavx2"
    )
    vendor = "amd" if "AMD" in machine_summary() else "intel"
    npy = "_numpy-avx2" if os.environ.get("NPY_DISABLE_CPU_FEATURES") else ""
    slug = best.lower().replace(" ", "").replace("-", "")
    return f"{vendor}_{slug}{npy}_mujoco{mujoco.__version__}"


def run(args) -> None:
    tag = args.tag or default_tag()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"{tag}: {machine_summary()}, MuJoCo {mujoco.__version__}", flush=True)
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        kinds = simulate_kinds(Path(tmp), args.samples_per_kind, args.workers)
    table = {k: np.concatenate([kinds[k], v]) for k, v in simulate_scenes().items()}
    seconds = time.perf_counter() - start
    raw = np.stack([table[f] for f in FLOAT_FIELDS], axis=1)
    meta = {
        "tag": tag,
        "machine": machine_summary(),
        "cpu_flags": sorted(f for f, on in isa_features().items() if on),
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "numpy_disabled_cpu_features": os.environ.get("NPY_DISABLE_CPU_FEATURES", ""),
        "python": platform.python_version(),
        "samples": len(table["label"]),
        "samples_per_kind": args.samples_per_kind,
        "labels_sha256": hashlib.sha256(table["label"].tobytes()).hexdigest(),
        "raw_sha256": hashlib.sha256(np.ascontiguousarray(raw).tobytes()).hexdigest(),
        "seconds": round(seconds, 1),
    }
    np.savez_compressed(out / f"{tag}.npz", **table)
    (out / f"{tag}.json").write_text(json.dumps(meta, indent=2) + "\n")
    print(json.dumps(meta, indent=2))


# --- comparing ------------------------------------------------------------------------------


def rule_margins(t: dict[str, np.ndarray], th: LabelThresholds | None = None):
    """(N,) smallest relative distance of a sample's raw outcome to a label threshold, and the
    name of that rule. Only the rules that can decide the sample count: the settle rules for
    all, the drive rules for a sample that was not statically unsafe."""
    th = th or LabelThresholds()
    roll, pitch = math.radians(th.roll_deg), math.radians(th.pitch_deg)
    settle = {
        "settle roll": np.abs(t["settle_roll_rad"] - roll) / roll,
        "settle pitch": np.abs(t["settle_pitch_rad"] - pitch) / pitch,
        "settle displacement": np.abs(t["settle_displacement_m"] - th.displacement_m)
        / th.displacement_m,
    }
    static_bad = (
        (t["settle_roll_rad"] > roll)
        | (t["settle_pitch_rad"] > pitch)
        | (t["settle_displacement_m"] > th.displacement_m)
    )
    drive = {
        "pass time": np.abs(np.nan_to_num(t["pass_time_s"], nan=np.inf) - th.time_s) / th.time_s,
        "drive roll": np.abs(t["max_roll_rad"] - roll) / roll,
        "drive pitch": np.abs(t["max_pitch_rad"] - pitch) / pitch,
        "lateral": np.abs(t["max_lateral_m"] - th.lateral_m) / th.lateral_m,
    }
    for v in drive.values():
        v[static_bad] = np.inf
    names = list(settle) + list(drive)
    stack = np.stack([*settle.values(), *drive.values()])
    return stack.min(axis=0), np.array(names)[stack.argmin(axis=0)]


MARGIN_BINS = (0.01, 0.05, 0.2)


def margin_bin(m: float) -> str:
    """The margin range ``m`` falls in: '0-1%', '1-5%', '5-20%' or '>= 20%'."""
    low = 0.0
    for edge in MARGIN_BINS:
        if m < edge:
            return f"{low:.0%}-{edge:.0%}".replace("%-", "-")
        low = edge
    return f">= {MARGIN_BINS[-1]:.0%}"


def compare_pair(a: dict, b: dict) -> dict:
    """Agreement of two label sets over their common samples (keyed by ``key``)."""
    common, ia, ib = np.intersect1d(a["key"], b["key"], return_indices=True)
    la, lb = a["label"][ia], b["label"][ib]
    raw_a = np.stack([a[f][ia] for f in FLOAT_FIELDS], 1)
    raw_b = np.stack([b[f][ib] for f in FLOAT_FIELDS], 1)
    same_raw = np.all((raw_a == raw_b) | (np.isnan(raw_a) & np.isnan(raw_b)), axis=1)
    differ = la != lb
    margin_a, rule_a = rule_margins({f: a[f][ia] for f in FLOAT_FIELDS})
    margin_b, rule_b = rule_margins({f: b[f][ib] for f in FLOAT_FIELDS})
    kinds = a["kind"][ia]
    by_kind = {}
    for kind in np.unique(kinds):
        sel = kinds == kind
        by_kind[str(kind)] = {"samples": int(sel.sum()), "differ": int(differ[sel].sum())}
    rows = []
    for i in np.flatnonzero(differ):
        near = int(np.argmin([margin_a[i], margin_b[i]]))
        rows.append(
            {
                "key": str(common[i]),
                "labels": [int(la[i]), int(lb[i])],
                "closest_rule": str((rule_a, rule_b)[near][i]),
                "margin": float(min(margin_a[i], margin_b[i])),
            }
        )
    names = [margin_bin(e * 0.99) for e in MARGIN_BINS] + [margin_bin(math.inf)]
    bins = {name: sum(margin_bin(r["margin"]) == name for r in rows) for name in names}
    # what a label rule with an "uncertain" band would flag: every sample that close to a
    # threshold in either set, and how many of the differing labels it would catch
    near = np.minimum(margin_a, margin_b)
    band = {
        f"< {edge:.0%}": {
            "share_of_samples": float((near < edge).mean()),
            "differing_caught": int((near[differ] < edge).sum()),
        }
        for edge in MARGIN_BINS
    }
    return {
        "samples": int(len(common)),
        "label_agreement": float(1 - differ.mean()),
        "labels_differ": int(differ.sum()),
        "raw_identical": float(same_raw.mean()),
        "scenes_differ": int(sum(r["key"].startswith("scene:") for r in rows)),
        "differ_by_kind": {k: v for k, v in by_kind.items() if v["differ"]},
        "differ_by_margin": bins,
        "uncertain_band": band,
        "differing": rows,
    }


def load_sets(folder: Path) -> dict[str, tuple[dict, dict]]:
    sets = {}
    for meta_path in sorted(folder.glob("*.json")):
        meta = json.loads(meta_path.read_text())
        with np.load(meta_path.with_suffix(".npz")) as z:
            sets[meta["tag"]] = (meta, {k: z[k] for k in z.files})
    return sets


def compare(args) -> None:
    folder = Path(args.dir)
    sets = load_sets(folder)
    if len(sets) < 2:
        sys.exit(f"{folder} holds {len(sets)} label set(s); run 'run' on two machines first")
    print(f"compared on {machine_summary()}")
    for tag, (meta, _) in sets.items():
        off = meta["numpy_disabled_cpu_features"]
        print(
            f"  {tag}: {meta['machine']}, MuJoCo {meta['mujoco']}, numpy {meta['numpy']}"
            f"{f' (disabled: {off})' if off else ''}, {meta['samples']} samples, "
            f"labels {meta['labels_sha256'][:12]}"
        )
    pairs = {}
    for (ta, (ma, a)), (tb, (mb, b)) in combinations(sets.items(), 2):
        r = compare_pair(a, b)
        same_mujoco = ma["mujoco"] == mb["mujoco"]
        pairs[f"{ta} vs {tb}"] = {"same_mujoco": same_mujoco, **r}
        print(
            f"\n{ta} vs {tb} ({'same' if same_mujoco else 'different'} MuJoCo): "
            f"labels agree on {r['label_agreement']:.2%} of {r['samples']} "
            f"({r['labels_differ']} differ, {r['scenes_differ']} of them behaviour scenes); "
            f"raw outcomes bit-identical on {r['raw_identical']:.2%}"
        )
        for kind, v in sorted(r["differ_by_kind"].items()):
            print(f"    {kind:<20} {v['differ']:>3} of {v['samples']}")
        if r["differing"]:
            print(
                "    by distance to the deciding threshold: "
                + ", ".join(f"{k}: {v}" for k, v in r["differ_by_margin"].items())
            )
            rules = {}
            for row in r["differing"]:
                rules[row["closest_rule"]] = rules.get(row["closest_rule"], 0) + 1
            print("    closest rule: " + ", ".join(f"{k}: {v}" for k, v in sorted(rules.items())))
            print(
                "    a band marked uncertain: "
                + "; ".join(
                    f"{k} flags {v['share_of_samples']:.1%} of samples, catches "
                    f"{v['differing_caught']} of {r['labels_differ']}"
                    for k, v in r["uncertain_band"].items()
                )
            )
    summary = {
        group: summarise([r for r in pairs.values() if r["same_mujoco"] == same])
        for group, same in (("same_mujoco", True), ("across_mujoco", False))
    }
    print(f"\nsummary: {json.dumps(summary)}")
    if args.json:
        sets_meta = {t: m for t, (m, _) in sets.items()}
        record = {"summary": summary, "sets": sets_meta, "pairs": pairs}
        Path(args.json).write_text(json.dumps(record, indent=2) + "\n")


def summarise(pairs: list[dict]) -> dict:
    """The worst pair of a group: its label agreement, differing labels and scenes."""
    if not pairs:
        return {"pairs": 0}
    worst = min(pairs, key=lambda r: r["label_agreement"])
    return {
        "pairs": len(pairs),
        "samples": worst["samples"],
        "label_agreement": worst["label_agreement"],
        "labels_differ": worst["labels_differ"],
        "scenes_differ": max(r["scenes_differ"] for r in pairs),
        "raw_identical": min(r["raw_identical"] for r in pairs),
        "differ_by_margin": worst["differ_by_margin"],
        "uncertain_band": worst["uncertain_band"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("run", help="simulate the fixed plan and write TAG.npz / TAG.json")
    p.add_argument("--samples-per-kind", type=int, default=120)
    p.add_argument("--tag", default="", help="name of the set (default: CPU kind + MuJoCo)")
    p.add_argument("--out", default=str(DEFAULT_DIR))
    p.add_argument("--workers", type=int, default=0)
    p.set_defaults(fn=run)
    c = sub.add_parser("compare", help="compare every label set in DIR")
    c.add_argument("dir", nargs="?", default=str(DEFAULT_DIR))
    c.add_argument("--json", default="", help="write the comparison here")
    c.set_defaults(fn=compare)
    args = parser.parse_args()
    args.fn(args)


if __name__ == "__main__":
    main()
