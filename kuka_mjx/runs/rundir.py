"""What keeps a run directory whole: atomic file replacement and one process at a time.

`write_atomic` replaces a file so that a crash at any instant leaves either the old or the
new contents, never a mix. `lock_runs` holds `.lock` in each run directory (filelock, an
OS lock that dies with its process, so a SIGKILL never leaves a stale lock); the lock file
records who holds it, so a second process can say whom it is waiting for.
"""

from __future__ import annotations

import contextlib
import datetime
import errno
import json
import os
import shutil
import socket
import tempfile
from collections.abc import Callable, Collection, Iterator, Sequence
from pathlib import Path

import filelock


class RunError(Exception):
    """A run directory that cannot be used as asked (exists, no checkpoint, mismatch)."""


LOCK_NAME = ".lock"
# Written by sweeps.run into each run directory it creates: only such a directory may be cleared.
SWEEP_MARKER = ".sweep-created"
# Everything train_runs (and a sweep) writes at a run directory's top level; `*.tmp` are
# write_atomic's and orbax's temporaries.
RUN_LAYOUT = frozenset(
    {
        "config.json", "metrics.csv", "timing.csv", "tb", "checkpoints", "checkpoint_digests", "curves.png",
        "policy", "final.json", LOCK_NAME, SWEEP_MARKER,
    }
)  # fmt: skip


@contextlib.contextmanager
def naming(path: Path) -> Iterator[None]:
    """An OSError inside names `path` (a failed write() carries no file name: "No space left on device")."""
    try:
        yield
    except OSError as e:
        if e.filename is not None:
            raise
        raise OSError(e.errno, e.strerror or str(e), str(path)) from e


def write_atomic(path: Path, text: str) -> None:
    """Replace `path` by `text`: written to a temporary file, fsynced, then renamed over it. A
    failed write (a full disk) leaves `path` as it was and no temporary file, and names `path`."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        with naming(path), open(tmp, "w", newline="") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
    except OSError:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)
    _fsync_dir(path.parent)  # the rename itself reaches the disk only with the directory's entry


def replace_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """`write(tmp)` writes the whole file at `tmp` (a figure's savefig, a video encoder), which
    then replaces `path` as in `write_atomic`. `tmp` keeps `path`'s name (encoders read the format
    from it) inside a `<name>.tmp` directory next to it (a temporary, to remove_run_files). A
    failure leaves `path` as it was (never a 0-byte file) and no temporary, and an OSError names
    `path`."""
    scratch = path.with_name(path.name + ".tmp")
    tmp = scratch / path.name
    try:
        with naming(path):
            shutil.rmtree(scratch, ignore_errors=True)  # what a killed writer left
            scratch.mkdir()
            write(tmp)
            if not tmp.is_file():
                raise OSError(errno.EIO, "nothing was written", str(path))
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(tmp, path)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    _fsync_dir(path.parent)


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def check_writable_dir(path: Path, flag: str) -> None:
    """`path` is a directory, or can be created as one: a RunError otherwise (checked before any work)."""
    probe = path
    while not probe.exists():
        if probe.is_symlink():  # a dangling symlink
            raise RunError(f"{flag} {path}: {probe} is a broken symbolic link")
        probe = probe.parent
    if not probe.is_dir():
        what = "is a file" if probe == path else f"is under the file {probe}"
        raise RunError(f"{flag} {path} {what}; pass a directory")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise RunError(f"{flag} {path}: {probe} is not writable")
    try:  # root passes os.access everywhere, and /proc or /sys pass it but take no files
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as e:
        raise RunError(f"{flag} {path}: cannot write in {probe} ({e.strerror})") from None


def check_writable_file(path: Path, flag: str, overwrite: bool = False) -> None:
    """`path` can be written as a file in an existing directory, and is new unless `overwrite`:
    a RunError otherwise (a typo must not replace, say, a run's config.json)."""
    if path.is_dir():
        raise RunError(f"{flag} {path} is a directory; pass a file name")
    if path.exists() and not overwrite:
        raise RunError(f"{flag} {path} already exists; pass --force to replace it, or another file name")
    if path.exists() and not os.access(path, os.W_OK):
        raise RunError(f"{flag} {path} is not writable")
    if not path.parent.is_dir():
        raise RunError(f"cannot write {flag} {path}: {path.parent} is not a directory")
    check_writable_dir(path.parent, flag)


def check_run_writable(run_dir: Path, flag: str) -> None:
    """An existing run directory and the folders in it that a run writes can all be written
    (a RunError otherwise, before any work): a read-only run must fail before training, not
    at its first checkpoint."""
    for d in (run_dir, *(run_dir / name for name in ("checkpoints", "checkpoint_digests", "tb", "policy"))):
        if d.is_dir() and not os.access(d, os.W_OK | os.X_OK):
            what = "is read-only" if d == run_dir else f"has a read-only {d.name}/"
            raise RunError(f"{flag} {run_dir} {what}; a run directory must be writable to continue it")


def is_empty_run_dir(run_dir: Path) -> bool:
    """Nothing in `run_dir` but (maybe) a lock file or a sweep's marker: nothing trained yet."""
    return not any(p.name not in (LOCK_NAME, SWEEP_MARKER) for p in run_dir.iterdir())


def check_new_run_dir(run_dir: Path) -> None:
    """A new run may go only into a missing or empty directory (a lock file or sweep marker aside)."""
    if run_dir.is_dir() and not is_empty_run_dir(run_dir):
        raise RunError(f"{run_dir} already exists and is not empty; pass --resume {run_dir} or choose another --out")


def foreign_files(run_dir: Path) -> list[str]:
    """Entries at `run_dir`'s top level that no run or sweep writes (a user's files)."""
    return sorted(p.name for p in run_dir.iterdir() if p.name not in RUN_LAYOUT and not p.name.endswith(".tmp"))


def remove_run_files(run_dir: Path, keep: Collection[str] = ()) -> None:
    """Delete what a run writes in `run_dir` (RUN_LAYOUT, temporaries) but the names in `keep`,
    and the directory if nothing else is left: a user's file in it is never removed.

    The lock file is never deleted while anyone holds it: deleting it would leave the holder
    locking a file no one else can see, and a second process could lock the directory anew.
    It goes only when this process does not hold it and can take it at once."""
    if not run_dir.is_dir():
        return
    for p in run_dir.iterdir():
        if p.name in keep or p.name == LOCK_NAME:
            continue
        if p.name in RUN_LAYOUT or p.name.endswith(".tmp"):
            shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
    lock_file = run_dir / LOCK_NAME
    if LOCK_NAME not in keep and lock_file.exists() and run_dir.absolute() not in _HELD:
        _unlink_if_free(lock_file)
    with contextlib.suppress(OSError):
        run_dir.rmdir()


def _unlink_if_free(lock_file: Path) -> None:
    """Delete `lock_file` if no process holds it (under the lock: `_acquire` checks, once it holds
    a lock, that its file is still the one at the path, so a process racing this one retries)."""
    lock = filelock.FileLock(lock_file, timeout=0)
    try:
        lock.acquire()
    except (filelock.Timeout, OSError):
        return
    try:
        lock_file.unlink(missing_ok=True)
    finally:
        lock.release()


def check_not_in_use(run_dir: Path) -> None:
    """A RunError naming the holder if another process holds `run_dir`'s lock now: checked before a
    resume reads the directory, whose files a running process is still writing (its checkpoint or
    config may not be there yet). Creates nothing; training takes the lock itself."""
    lock_file = run_dir / LOCK_NAME
    if run_dir.absolute() in _HELD or not lock_file.is_file():
        return
    lock = filelock.FileLock(lock_file, timeout=0)
    try:
        lock.acquire()
    except filelock.Timeout:
        raise RunError(f"{run_dir} is in use by {_holder(lock_file)}; wait for it to finish") from None
    except OSError:  # unreadable or read-only: the writability checks that follow say so
        return
    lock.release()


def _holder(lock_file: Path) -> str:
    try:
        info = json.loads(lock_file.read_text())
        return f"pid {int(info['pid'])} on {info['host']} (since {info['since']})"
    except (OSError, ValueError, KeyError, TypeError):
        return "another process (its lock file names no holder)"


def _same_file(fd: int, path: Path) -> bool:
    try:
        a, b = os.fstat(fd), os.stat(path)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _acquire(run_dir: Path) -> filelock.BaseFileLock:
    for _ in range(100):  # a lock file deleted under us (by `_unlink_if_free`) is taken again
        try:
            run_dir.mkdir(parents=True, exist_ok=True)
            lock = filelock.FileLock(run_dir / LOCK_NAME, timeout=0)
            lock.acquire()
        except filelock.Timeout:
            raise RunError(f"{run_dir} is in use by {_holder(run_dir / LOCK_NAME)}; wait for it to finish") from None
        except OSError as e:
            reason = "read-only" if e.errno in (errno.EROFS, errno.EACCES, errno.EPERM) else e.strerror
            raise RunError(f"cannot lock {run_dir} ({reason}); a run directory must be writable") from None
        fd = lock._context.lock_file_fd
        if fd is not None and _same_file(fd, run_dir / LOCK_NAME):
            break
        lock.release()  # we lock a file that was deleted meanwhile: no one else would see it
    else:
        raise RunError(f"cannot lock {run_dir}: its lock file keeps being deleted")
    # Written through the locked descriptor: the lock file itself names its holder.
    stamp = datetime.datetime.now().isoformat(timespec="seconds")
    info = json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "since": stamp}).encode()
    # A full disk: the lock holds all the same, only its note of the holder is missing; the run's
    # first real write then fails naming its file, as every later one does.
    with contextlib.suppress(OSError):
        os.ftruncate(fd, 0)
        os.pwrite(fd, info, 0)
    return lock


# Directories this process holds: a sweep locks its runs, then train_runs locks them again.
_HELD: set[Path] = set()


@contextlib.contextmanager
def lock_runs(run_dirs: Sequence[Path]) -> Iterator[None]:
    """Hold the lock of every directory in `run_dirs` (created if missing), or a RunError naming
    the holder. Re-entrant within a process."""
    with contextlib.ExitStack() as stack:
        for d in run_dirs:
            key = Path(d).absolute()
            if key in _HELD:
                continue
            stack.callback(_acquire(Path(d)).release)
            _HELD.add(key)
            stack.callback(_HELD.discard, key)
        yield
