"""Benchmark plumbing: machine facts, bad input, the backend choice, the sensor-like maps."""

import json
import subprocess
import sys

import numpy as np
import pytest

from mtrmap.errors import MtrmapError
from mtrmap.evaluation.bench import bench_maps
from mtrmap.grid import ElevationMap
from mtrmap.hardware import isa_features, machine, native_bf16
from mtrmap.sensing.visibility import LidarConfig, observed


def test_machine_facts_name_the_isa_and_honour_the_onednn_cap(monkeypatch):
    isa = isa_features()
    assert set(isa) >= {"AVX2", "AVX-512F", "AVX-512 VNNI", "AVX-512 BF16", "AMX-BF16"}
    facts = machine()
    assert facts["isa"] == [name for name, present in isa.items() if present]
    native = isa["AMX-BF16"] or isa["AVX-512 BF16"]
    for uncapped in ("DEFAULT", "ALL"):
        monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", uncapped)
        assert native_bf16() == native
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "AVX512_CORE")
    assert not native_bf16()  # oneDNN capped below bf16: bf16 would be emulated
    assert machine()["onednn_max_cpu_isa"] == "AVX512_CORE"


def test_bench_refuses_maps_smaller_than_the_receptive_field():
    with pytest.raises(MtrmapError, match="smaller than the student's 45 x 45"):
        bench_maps([30], 0.04, None)
    small = ElevationMap.from_array(np.zeros((40, 100)), 0.04)
    with pytest.raises(MtrmapError, match="--input: a 100 x 40-cell map"):
        bench_maps([], 0.04, small)


def test_bench_command_exits_non_zero_with_the_message():
    run = subprocess.run(
        [sys.executable, "-m", "mtrmap", "bench", "--sides", "1"], capture_output=True, text=True
    )
    assert run.returncode != 0
    assert "smaller than the student's 45 x 45-cell receptive field" in run.stderr
    assert "Traceback" not in run.stderr


def test_lidar_leaves_a_blind_zone_rings_and_a_shadow_behind_a_wall():
    h = np.zeros((301, 301), np.float32)
    h[120:181, 200:203] = 1.0  # a 1 m wall 2 m east of the sensor, across the rays
    emap = ElevationMap.from_array(h, 0.04)
    cfg = LidarConfig(ring_halfwidth_deg=0.3)
    seen = observed(emap, (150, 150), cfg)
    assert not seen[150, 150:170].any()  # within the 1 m blind radius
    behind = seen[150, 210:300]
    free = seen[150, 0:90]  # the same ranges west of the sensor, unobstructed
    assert free.any() and not behind.any()  # the ground behind the wall is in its shadow
    # on flat ground each beam draws a ring at range h / tan(-angle), with gaps between
    north = seen[150:, 150]  # cells north of the sensor, index = range in cells
    ranges = [cfg.sensor_height_m / np.tan(np.radians(-a)) / 0.04 for a in (-15, -13)]
    assert north[int(round(ranges[0]))] and north[int(round(ranges[1]))]
    assert not north[int(round(sum(ranges) / 2))]  # between the two lowest rings
    assert not north[30 : int(ranges[0]) - 2].any()  # below the lowest beam


def test_backend_choice_is_correct_fastest_and_cached(tmp_path, monkeypatch):
    from mtrmap.mapping import backend
    from mtrmap.mapping.mtrmapper import MTrMapper
    from mtrmap.pretrained import pretrained_student

    monkeypatch.setenv("MTRMAP_CACHE_DIR", str(tmp_path))
    mapper = MTrMapper.from_checkpoint(pretrained_student(), backend="auto")
    cached = list((tmp_path / "backend").glob("*.json"))
    assert len(cached) == 1
    choice = json.loads(cached[0].read_text())
    assert "torch-fp32" in choice["fps"]  # the reference is always a candidate
    fastest = max(choice["fps"], key=choice["fps"].get)
    assert f"{mapper.backend}-{mapper.precision}" == fastest
    assert (mapper.precision == "bf16") <= native_bf16()  # never emulated bf16

    def no_measuring(*_args):
        raise AssertionError("the cached choice should be used")

    monkeypatch.setattr(backend, "_measure", no_measuring)
    again = MTrMapper.from_checkpoint(pretrained_student(), backend="auto")
    assert (again.backend, again.precision) == (mapper.backend, mapper.precision)
