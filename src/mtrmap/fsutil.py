"""File-system helpers: atomic writes, reproducible ``.npz`` archives, one writer per folder.

Every artifact is written to a temporary file beside its target and renamed into place, so an
interrupted run never leaves a half-written file where a finished one is expected. A folder
that a command fills (a dataset, a terrain set) is locked while it is written, so two commands
never write into one folder at once.
"""

from __future__ import annotations

import contextlib
import datetime
import io
import json
import os
import sys
import tempfile
import zipfile
from collections.abc import Iterator, Mapping
from pathlib import Path

import numpy as np

from mtrmap.errors import MtrmapError

try:
    import fcntl
except ImportError:  # Windows: no advisory locks; folders are then not locked
    fcntl = None  # type: ignore[assignment]

# A fixed timestamp for archive members: numpy's own savez stamps the current time, which would
# make the same tile differ byte for byte between runs.
_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; move it onto ``path`` only if the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual mode
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def remove_stale_temporaries(folder: Path) -> int:
    """Delete temporary files an interrupted run left in ``folder``; returns how many."""
    stale = list(Path(folder).glob(".*.tmp")) if Path(folder).is_dir() else []
    for path in stale:
        path.unlink(missing_ok=True)
    return len(stale)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def npz_bytes(arrays: Mapping[str, np.ndarray]) -> bytes:
    """A compressed ``.npz`` archive of ``arrays`` whose bytes depend only on the arrays."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, value in arrays.items():
            member = io.BytesIO()
            np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED
            archive.writestr(info, member.getvalue())
    return buffer.getvalue()


def save_npz(path: str | Path, arrays: Mapping[str, np.ndarray]) -> None:
    """Write a reproducible, compressed ``.npz`` atomically (no pickled objects)."""
    atomic_write_bytes(path, npz_bytes(arrays))


def keyed_cache(folder: str | Path, key: dict, holds: str) -> Path:
    """Claim ``folder`` (made if missing) as a cache of what ``key`` (JSON) describes, by its
    ``key.json``. Raises MtrmapError "``folder`` holds ``holds``" when it was made for another
    key, so caches of different runs are never mixed."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    key_path = folder / "key.json"
    text = json.dumps(key, sort_keys=True)
    if key_path.is_file() and key_path.read_text() != text:
        raise MtrmapError(f"{folder} holds {holds}; use another --out")
    atomic_write_bytes(key_path, text.encode())
    return folder


def user_cache_dir() -> Path:
    """Where mtrmap keeps caches that can be recomputed: ``$MTRMAP_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/mtrmap``, else ``~/.cache/mtrmap``. Never a dataset or run folder, whose
    contents are checksummed or compared."""
    if os.environ.get("MTRMAP_CACHE_DIR"):
        return Path(os.environ["MTRMAP_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "mtrmap"


# --- one writer per folder ------------------------------------------------------------------

LOCK_NAME = ".mtrmap.lock"


@contextlib.contextmanager
def folder_lock(folder: str | Path) -> Iterator[Path]:
    """Hold an exclusive advisory lock on ``folder`` (created if missing) for the block.

    The lock is ``flock`` on ``folder/.mtrmap.lock``, which holds the writer's pid, start time
    and command for the message a second writer gets. The kernel drops the lock when its holder
    dies, however it dies, so a stale lock file never blocks a re-run. The file is removed on
    release, and so are the folders this call created if nothing else was put in them: a
    command that fails at once leaves no empty folder behind. Raises MtrmapError when another
    process holds the lock or the folder cannot be created.
    """
    folder = Path(folder)
    created = [f for f in (folder, *folder.parents) if not f.exists()]
    make_folder(folder)
    fd = _acquire(folder / LOCK_NAME, folder)
    try:
        yield folder / LOCK_NAME
    finally:
        with contextlib.suppress(OSError):
            (folder / LOCK_NAME).unlink()  # while still held: no one can lock a removed file
        os.close(fd)
        with contextlib.suppress(OSError):
            for made in created:  # the deepest first; rmdir stops at the first non-empty one
                made.rmdir()


def refuse_if_locked(folder: str | Path) -> None:
    """Raise MtrmapError if another process is writing ``folder`` (holds its folder lock)."""
    path = Path(folder) / LOCK_NAME
    if fcntl is None or not path.is_file():
        return
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return  # removed meanwhile, or unreadable: then it is not ours to judge
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        raise _locked_error(Path(folder), fd) from None
    finally:
        os.close(fd)


def make_folder(folder: Path) -> None:
    """``mkdir -p`` with a message for a person when it cannot be done."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise MtrmapError(f"{folder} is a file, not a folder; choose another --out") from None
    except OSError as err:
        raise MtrmapError(
            f"cannot create the folder {folder}: {err.strerror or err}; "
            "choose an --out in a folder you can write to"
        ) from None


def _acquire(path: Path, folder: Path) -> int:
    """Open and lock ``path``; the open descriptor is the lock."""
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as err:
            raise MtrmapError(
                f"cannot write into {folder}: {err.strerror or err}; "
                "choose an --out in a folder you can write to"
            ) from None
        if fcntl is None:
            return fd
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            error = _locked_error(folder, fd)
            os.close(fd)
            raise error from None
        if _same_file(fd, path):  # not removed by its previous holder between open and lock
            _write_holder(fd)
            return fd
        os.close(fd)


def _same_file(fd: int, path: Path) -> bool:
    try:
        return os.stat(path).st_ino == os.fstat(fd).st_ino
    except OSError:
        return False


def _write_holder(fd: int) -> None:
    """Record who holds the lock, for the message another writer gets."""
    holder = {
        "pid": os.getpid(),
        "started": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "command": " ".join(sys.argv)[:300],
    }
    os.ftruncate(fd, 0)
    os.pwrite(fd, (json.dumps(holder) + "\n").encode(), 0)


def _locked_error(folder: Path, fd: int) -> MtrmapError:
    try:
        holder = json.loads(os.pread(fd, 4096, 0) or b"{}")
    except (OSError, ValueError):
        holder = {}
    holder = holder if isinstance(holder, dict) else {}
    who = f"process {holder['pid']}" if "pid" in holder else "another process"
    since = f" (started {holder['started']}: {holder.get('command', '?')})" if holder else ""
    return MtrmapError(
        f"{folder} is being written by {who}{since}; wait for it to finish or stop it"
    )
