"""Faults in `mtrmap terrain` and `mtrmap simulate` (issue 12): workers die with their parent, one
writer per folder, a failed run leaves nothing that blocks its retry, damaged tiles are found."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from mtrmap.errors import MtrmapError
from mtrmap.fsutil import LOCK_NAME
from mtrmap.sim.batch import SimulateConfig, simulate_dataset
from mtrmap.sim.sampling import PlanConfig
from mtrmap.terrain import batch as terrain_batch
from mtrmap.terrain.batch import CONFIG_NAME, check_tile_memory, write_tiles
from mtrmap.terrain.tile import TileConfig
from mtrmap.workers import worker_pool

SMALL = TileConfig(size_m=5.0)
TINY = TileConfig(size_m=3.0)


@pytest.fixture(scope="module")
def tiles(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tiles")
    write_tiles(out, SMALL, 2, seed=3, workers=1)
    return out


def config(samples: int = 32, seed: int = 0) -> SimulateConfig:
    plan = PlanConfig(samples=samples, shard_size=16, edge_margin_m=1.2, force_split="train")
    return SimulateConfig(plan=plan, seed=seed)


def truncate(path: Path, keep: int = 3000) -> bytes:
    """Cut ``path`` to its first ``keep`` bytes; returns the original bytes."""
    data = path.read_bytes()
    path.write_bytes(data[:keep])
    return data


# --- processes ------------------------------------------------------------------------------


def group_members(pgid: int) -> set[int]:
    """Live (not zombie) processes of process group ``pgid``, read from /proc."""
    alive = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # ended while we looked
        state, pgrp = fields[0], int(fields[2])
        if pgrp == pgid and state not in "ZX":
            alive.add(int(stat.parent.name))
    return alive


def wait_until(condition, timeout_s: float, step_s: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(step_s)
    return condition()


def wait_or_dump(proc: subprocess.Popen, timeout_s: float, stderr: Path) -> int:
    """``proc``'s exit status; if it has not exited within ``timeout_s``, fail with the stack of
    each of its threads (faulthandler's dump on SIGABRT) and the states of its process group."""
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        members = {pid: _proc_state(pid) for pid in group_members(proc.pid)}
        os.kill(proc.pid, signal.SIGABRT)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(10)
        pytest.fail(
            f"the parent had not exited {timeout_s:.0f} s after the signal; its group "
            f"{members}; its stderr, with its threads' stacks:\n{stderr.read_text()[-6000:]}"
        )


def _proc_state(pid: int) -> str:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()[:80]
    except OSError:
        return "gone"
    return f"{stat} {cmd}"


def simulate_command(tiles: Path, out: Path, workers: int = 2) -> list[str]:
    return [
        sys.executable,
        "-m",
        "mtrmap",
        "simulate",
        "--terrains",
        str(tiles),
        "--out",
        str(out),
        "--samples",
        "3000",
        "--workers",
        str(workers),
    ]


@pytest.fixture
def ctrl_c_reaches_python():
    """Ctrl-C raising KeyboardInterrupt in this process and its children, as in a terminal. A
    test run started by a shell as a background job (``cmd &``) inherits SIGINT ignored, which
    Python then leaves ignored and passes on to every child: no Ctrl-C would reach them."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="reads /proc")
@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGINT])
def test_no_worker_outlives_a_killed_or_interrupted_simulate(
    tiles, tmp_path, signum, ctrl_c_reaches_python
):
    """``kill -9`` of the parent, or Ctrl-C (SIGINT to the whole process group, as a terminal
    sends it). The parent leads its own process group, so its forked workers are in it."""
    out = tmp_path / "d"
    with open(tmp_path / "stderr", "w") as stderr:
        proc = subprocess.Popen(
            simulate_command(tiles, out),
            stdout=subprocess.DEVNULL,
            stderr=stderr,
            start_new_session=True,
            env={**os.environ, "PYTHONFAULTHANDLER": "1"},  # SIGABRT dumps every thread's stack
        )
    try:
        assert wait_until(lambda: len(group_members(proc.pid) - {proc.pid}) >= 2, 60)
        wait_until(lambda: any((out / "shards").glob("*.parquet")), 2)  # mid-run
        if signum == signal.SIGINT:
            os.killpg(proc.pid, signum)
        else:
            os.kill(proc.pid, signum)
        returncode = wait_or_dump(proc, 30, tmp_path / "stderr")
        ended = wait_until(lambda: not group_members(proc.pid), 5)
        assert ended, f"processes {group_members(proc.pid)} outlived their parent"
    finally:
        if group_members(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.kill()
        proc.wait()
    assert not (out / "manifest.json").exists(), "the signal must land mid-run"
    if signum == signal.SIGINT:
        assert returncode == 130
        assert "Traceback" not in (tmp_path / "stderr").read_text(), "a worker's Ctrl-C trace"


def _sleep_or_fail(i: int) -> int:
    if i == 0:
        time.sleep(0.3)
        raise ValueError("job 0 failed")
    time.sleep(60)
    return i


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.mark.parametrize("failure", ["job", "interrupt"])
def test_pool_ends_its_workers_when_a_job_fails_or_on_ctrl_c(failure):
    start = time.monotonic()
    with pytest.raises(ValueError if failure == "job" else KeyboardInterrupt):
        with worker_pool(2) as pool:
            results = pool.map(_sleep_or_fail, range(6))
            pids = list(pool._processes)
            if failure == "interrupt":
                raise KeyboardInterrupt
            list(results)
    assert time.monotonic() - start < 20, "the pool waited for jobs it should have stopped"
    assert len(pids) == 2 and all(map(_gone, pids)), "workers outlived the pool"


PARENT_SCRIPT = """
import os, sys, time
from mtrmap import workers
workers._set_parent_death_signal = lambda signum: False  # only the portable watch is left
pool_cm = workers.worker_pool(2)
pool = pool_cm.__enter__()
pool.map(time.sleep, [60, 60])
print(" ".join(map(str, pool._processes)), flush=True)
os._exit(0)  # no clean-up of any kind: as if killed
"""


def test_without_the_death_signal_workers_still_notice_their_parent_is_gone():
    result = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(PARENT_SCRIPT)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    pids = [int(p) for p in result.stdout.split()]
    assert len(pids) == 2, result.stderr
    try:
        assert wait_until(lambda: all(map(_gone, pids)), 5), "orphaned workers kept running"
    finally:
        for pid in pids:
            if not _gone(pid):
                os.kill(pid, signal.SIGKILL)


# --- one writer per folder ------------------------------------------------------------------

HOLDER_SCRIPT = """
import sys, time
from mtrmap.fsutil import folder_lock
with folder_lock(sys.argv[1]):
    print("locked", flush=True)
    time.sleep(60)
"""


def hold_lock(folder: Path) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(HOLDER_SCRIPT), str(folder)],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline().strip() == "locked"
    return proc


def test_a_second_writer_is_refused_with_the_first_ones_pid(tiles, tmp_path):
    holder = hold_lock(tmp_path / "d")
    try:
        with pytest.raises(MtrmapError, match=rf"being written by process {holder.pid} \("):
            simulate_dataset(tiles, tmp_path / "d", config(), workers=1)
        with pytest.raises(MtrmapError, match=rf"being written by process {holder.pid}"):
            write_tiles(tmp_path / "d", TINY, 1, seed=0, workers=1)
        assert sorted(p.name for p in (tmp_path / "d").iterdir()) == [LOCK_NAME]
    finally:
        holder.kill()  # the kernel drops a dead holder's lock
        holder.wait()
    simulate_dataset(tiles, tmp_path / "d", config(16), workers=1)
    assert not (tmp_path / "d" / LOCK_NAME).exists(), "the lock file must go with the run"
    assert (tmp_path / "d" / "manifest.json").is_file()


def test_simulate_refuses_terrains_that_are_being_written(tiles, tmp_path):
    holder = hold_lock(tmp_path / "t")
    try:
        with pytest.raises(MtrmapError, match="t is being written by process"):
            simulate_dataset(tmp_path / "t", tmp_path / "d", config(), workers=1)
        assert not (tmp_path / "d").exists()
    finally:
        holder.kill()
        holder.wait()


def test_another_seed_into_a_dataset_is_refused_as_such(tiles, tmp_path):
    simulate_dataset(tiles, tmp_path / "d", config(16, seed=0), workers=1)
    with pytest.raises(MtrmapError, match="another configuration or seed"):
        simulate_dataset(tiles, tmp_path / "d", config(16, seed=1), workers=1)


def test_a_preparation_killed_before_the_plan_is_not_a_foreign_folder(tiles, tmp_path):
    """What `kill -9` during the tile copies leaves: tile copies (one of other terrain), no
    plan.json, no shard, a stale lock file. A re-run starts afresh, not 'not a dataset'."""
    out = tmp_path / "d"
    (out / "tiles").mkdir(parents=True)
    (out / "shards").mkdir()
    shutil.copy(tiles / "tile_00001.npz", out / "tiles" / "tile_00000.npz")
    (out / LOCK_NAME).write_text('{"pid": 1}\n')
    simulate_dataset(tiles, out, config(16), workers=1)
    fresh = simulate_dataset(tiles, tmp_path / "fresh", config(16), workers=1)
    for name in ("tile_00000.npz", "tile_00001.npz"):
        assert (out / "tiles" / name).read_bytes() == (fresh / "tiles" / name).read_bytes()


# --- clean failure, retry works -------------------------------------------------------------


def test_a_huge_tile_is_refused_before_allocating_and_blocks_nothing(tmp_path):
    out = tmp_path / "t"
    start = time.monotonic()
    with pytest.raises(MtrmapError, match=r"2500000 x 2500000 cells .* TB .* the limit is"):
        write_tiles(out, TileConfig(size_m=100000), 1, seed=0, workers=1)
    assert time.monotonic() - start < 1
    assert not out.exists()
    assert len(write_tiles(out, TileConfig(size_m=6), 1, seed=0, workers=1)) == 1


def test_the_workers_are_capped_by_the_memory_limit(monkeypatch):
    monkeypatch.setattr(terrain_batch, "memory_limit_bytes", lambda: int(2.5 * SMALL.memory_bytes))
    assert check_tile_memory(SMALL, 8) == 2
    assert check_tile_memory(SMALL, 1) == 1
    monkeypatch.setattr(terrain_batch, "memory_limit_bytes", lambda: SMALL.memory_bytes - 1)
    with pytest.raises(MtrmapError, match="needs about"):
        check_tile_memory(SMALL, 1)


def test_the_memory_estimate_covers_what_a_tile_allocates():
    import tracemalloc

    from mtrmap.terrain.tile import generate_tile

    cfg = TileConfig(size_m=6.0, kinds=("dunes",), blocks=1)  # the hungriest generator
    tracemalloc.start()
    generate_tile(cfg, 0)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak <= cfg.memory_bytes < 4 * peak


def test_terrain_config_is_written_only_once_a_tile_is_made(tmp_path, monkeypatch):
    def fail(*args, **kwargs):
        raise MemoryError("no memory for this tile")

    monkeypatch.setattr(terrain_batch, "generate_tile", fail)
    with pytest.raises(MemoryError):
        write_tiles(tmp_path / "t", TINY, 2, seed=0, workers=1)
    assert not (tmp_path / "t" / CONFIG_NAME).exists()
    monkeypatch.undo()
    write_tiles(tmp_path / "t", TileConfig(size_m=4.0), 2, seed=0, workers=1)
    assert json.loads((tmp_path / "t" / CONFIG_NAME).read_text())["tile"]["size_m"] == 4.0


def test_terrain_rerun_remakes_truncated_and_damaged_tiles(tmp_path, capsys):
    paths = write_tiles(tmp_path / "t", TINY, 3, seed=5, workers=1)
    good = [p.read_bytes() for p in paths]
    truncate(paths[2])
    damaged = bytearray(good[1])
    damaged[len(damaged) // 2] ^= 0xFF  # inside the compressed heights: a CRC failure
    paths[1].write_bytes(bytes(damaged))
    capsys.readouterr()
    write_tiles(tmp_path / "t", TINY, 3, seed=5, workers=2)
    assert [p.read_bytes() for p in paths] == good
    err = capsys.readouterr().err
    assert "tile_00002.npz is unreadable" in err and "tile_00001.npz is unreadable" in err
    assert "tile_00000.npz" not in err


def test_terrain_rerun_refuses_a_tile_of_another_seed(tmp_path):
    write_tiles(tmp_path / "a", TINY, 1, seed=1, workers=1)
    write_tiles(tmp_path / "b", TINY, 2, seed=2, workers=1)
    shutil.copy(tmp_path / "a" / "tile_00000.npz", tmp_path / "b" / "tile_00000.npz")
    (tmp_path / "b" / CONFIG_NAME).unlink()  # only the tile itself can tell
    with pytest.raises(MtrmapError, match="tile_00000.npz was made with another config"):
        write_tiles(tmp_path / "b", TINY, 2, seed=2, workers=1)


@pytest.mark.parametrize("existing", [False, True])
def test_simulate_on_a_truncated_tile_names_it_and_leaves_the_folder_as_found(
    tiles, tmp_path, existing
):
    terrains = tmp_path / "t"
    shutil.copytree(tiles, terrains)
    good = truncate(terrains / "tile_00001.npz")
    out = tmp_path / "runs" / "d"
    if existing:
        out.mkdir(parents=True)
    with pytest.raises(MtrmapError, match=r"t/tile_00001\.npz is truncated or damaged"):
        simulate_dataset(terrains, out, config(), workers=1)
    assert out.exists() == existing and (tmp_path / "runs").exists() == existing
    assert not existing or not list(out.iterdir()), "the failed run left files behind"
    (terrains / "tile_00001.npz").write_bytes(good)
    simulate_dataset(terrains, out, config(), workers=1)
    assert (out / "manifest.json").is_file()


def test_a_failure_before_the_first_shard_keeps_a_previous_partial_dataset(tiles, tmp_path):
    out = simulate_dataset(tiles, tmp_path / "d", config(32), workers=1)
    (out / "manifest.json").unlink()
    shard = sorted((out / "shards").iterdir())[-1]
    shard.unlink()
    (out / "tiles" / "tile_00001.npz").unlink()
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    terrains = tmp_path / "t"
    shutil.copytree(tiles, terrains)
    truncate(terrains / "tile_00001.npz")
    with pytest.raises(MtrmapError, match="truncated"):
        simulate_dataset(terrains, out, config(32), workers=1)
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before


@pytest.mark.parametrize("name, value", [("simulate", -1), ("terrain", -2), ("terrain", 1.5)])
def test_a_negative_worker_count_is_refused_with_the_allowed_range(tiles, tmp_path, name, value):
    with pytest.raises(MtrmapError, match=r"--workers must be a whole number >= 0 \(0 = all"):
        if name == "simulate":
            simulate_dataset(tiles, tmp_path / "o", config(), workers=value)
        else:
            write_tiles(tmp_path / "o", TINY, 1, seed=0, workers=value)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("where", ["file", "under_a_file"])
def test_an_out_that_cannot_be_a_folder_is_a_clear_error(tiles, tmp_path, where):
    (tmp_path / "f").write_text("not a folder")
    out = tmp_path / "f" if where == "file" else tmp_path / "f" / "d"
    message = "is a file, not a folder" if where == "file" else "cannot create the folder"
    with pytest.raises(MtrmapError, match=message):
        simulate_dataset(tiles, out, config(), workers=1)
    with pytest.raises(MtrmapError, match=message):
        write_tiles(out, TINY, 1, seed=0, workers=1)


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into a read-only folder")
def test_a_read_only_out_is_a_clear_error(tiles, tmp_path):
    (tmp_path / "ro").mkdir()
    (tmp_path / "ro").chmod(0o555)
    try:
        with pytest.raises(MtrmapError, match="cannot write into"):
            simulate_dataset(tiles, tmp_path / "ro", config(), workers=1)
    finally:
        (tmp_path / "ro").chmod(0o755)


@pytest.mark.slow
def test_ray_tasks_are_cancelled_and_local_ray_shut_down_when_a_task_fails(tiles, tmp_path):
    pytest.importorskip("ray")
    from mtrmap.sim.batch import prepare
    from mtrmap.sim.ray_backend import run_on_ray

    jobs = prepare(tmp_path / "d", tiles, config(64))
    (tmp_path / "d" / "tiles" / "tile_00000.npz").unlink()  # the first tile's tasks fail
    import ray

    with pytest.raises(Exception, match="tile_00000"):
        list(run_on_ray(jobs))
    assert not ray.is_initialized()


def _sleep(seconds: float) -> float:
    time.sleep(seconds)
    return seconds


def test_ctrl_c_that_lands_on_another_thread_still_interrupts_the_wait_for_results(
    ctrl_c_reaches_python,
):
    """The kernel hands a Ctrl-C sent to the process group to any thread of the parent, such as
    the pool's manager thread. Python then only notes it, and a main thread asleep on a lock
    with no timeout (``pool.map``) slept until the job ended. The results' wait wakes in
    slices and raises it."""
    import threading

    from mtrmap.workers import interruptible_map

    def interrupt_from_this_thread():
        time.sleep(1.0)
        signal.pthread_kill(threading.get_ident(), signal.SIGINT)  # not the main thread

    start = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        with worker_pool(2) as pool:
            threading.Thread(target=interrupt_from_this_thread, daemon=True).start()
            list(interruptible_map(pool, _sleep, [30.0, 30.0, 30.0]))
    assert time.monotonic() - start < 10, "the main thread slept through the Ctrl-C"
    with worker_pool(2) as pool:  # and without one, the results in order, as pool.map's
        assert list(interruptible_map(pool, _sleep, [0.01, 0.02, 0.0])) == [0.01, 0.02, 0.0]
