"""Writing outputs so that a reader sees the previous output or the new one, never a mix.

Everything is first written into a temporary sibling directory, compiled again there, and only
then renamed into place; the files of the previous output (as listed by its manifest) are moved
aside first, its main MJCF first of all, and the new main MJCF arrives last, so whenever the main
MJCF exists it belongs to one complete output. Files no previous output lists are never
overwritten. A lock (``flock``) makes a second concurrent writer to the same output refuse.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import uuid
from collections.abc import Callable
from pathlib import Path

from real2sim.errors import OutputError
from real2sim.fsutil import dead_entries, pid_alive

MANIFEST_FORMAT = "real2sim-scene"
LABELS = "labels.png"  # the per-pixel object label image of a scene output (real2sim.manifest)
JOURNAL = ".entries.json"  # in the .<stem>.old-* folder of a commit in progress


@contextlib.contextmanager
def output_lock(out_dir: Path, stem: str):
    """Exclusive lock on ``out_dir/stem``; a concurrent writer gets OutputError.

    The lock is an ``flock`` on ``.<stem>.lock`` (released by the kernel when its holder dies,
    so a lock left by a killed run is taken over), holding the holder's pid; a lock file naming
    another live process is respected too. The file is removed when the holder is done.
    """
    _mkdir(out_dir)
    lock = out_dir / f".{stem}.lock"
    for _ in range(20):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_RDWR, 0o644)
        except OSError as e:
            raise OutputError(
                f"Cannot create the lock file {lock}: {e.strerror or e}. Check "
                "that the output folder is writable, or choose another --out."
            ) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise OutputError(_busy(out_dir, stem, _lock_pid(lock))) from None
        try:
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if not same:  # the previous holder removed the file while we waited on it: retry
            os.close(fd)
            continue
        pid = _live_writer(lock)
        if pid:
            os.close(fd)
            raise OutputError(_busy(out_dir, stem, pid))
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        break
    else:
        raise OutputError(f"Cannot lock {lock}.")
    try:
        yield
    finally:
        lock.unlink(missing_ok=True)
        os.close(fd)


def check_unlocked(out_dir: Path, stem: str) -> None:
    """Refuse before any work an output another live real2sim process is writing: its lock
    file ``.<stem>.lock`` names a live pid (:func:`output_lock` checks again when it takes the
    lock). Only reads the file: a probe that took the ``flock`` could make that writer's own
    non-blocking attempt fail."""
    pid = _live_writer(Path(out_dir) / f".{stem}.lock")
    if pid:
        raise OutputError(_busy(Path(out_dir), stem, pid))


def _busy(out_dir: Path, stem: str, pid: int) -> str:
    return (
        f"Another real2sim process (pid {pid or '?'}) is writing {out_dir / stem}.*; wait "
        "for it or choose another --out."
    )


def _live_writer(lock: Path) -> int:
    """The pid a lock file names when it is another live process's, else 0."""
    pid = _lock_pid(lock)
    return pid if pid and pid != os.getpid() and pid_alive(pid) else 0


def _lock_pid(lock: Path) -> int:
    try:
        return int(lock.read_text().strip() or 0)
    except (OSError, ValueError):
        return 0


def _mkdir(d: Path) -> None:
    """``mkdir -p`` that reports failures as OutputError naming the folder and the fix."""
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(
            f"Cannot create the output folder {d}: {e.strerror or e}. Choose an "
            "--out whose folder can be created (writable, no file in the way)."
        ) from None


def check_output_dir(out_dir: Path, stem: str, entries: list[str]) -> None:
    """Refuse to overwrite anything in ``out_dir`` that no previous real2sim output owns.

    ``entries`` are the names the new output will take; those that exist must be listed in the
    manifest ``<stem>.json`` of a previous real2sim output there (the manifest itself included).
    """
    out_dir = Path(out_dir)
    for d in (out_dir, *out_dir.parents):
        if d.exists():
            if not d.is_dir():
                raise OutputError(
                    f"Cannot write the output into {out_dir}: {d} is a file, not a "
                    "folder. Choose another --out."
                )
            break
    owned = set(previous_entries(out_dir, stem))
    if owned:
        owned.add(f"{stem}.json")
    owned |= killed_commit_entries(out_dir, stem)
    foreign = sorted(
        e
        for e in set(entries)
        if e not in owned and ((out_dir / e).exists() or (out_dir / e).is_symlink())
    )
    if foreign:
        raise OutputError(
            f"{out_dir} already holds {foreign}, which no previous real2sim output "
            f"there lists (in {stem}.json); refusing to overwrite them. Move them "
            "away or choose another --out."
        )


def previous_entries(out_dir: Path, stem: str) -> list[str]:
    """Entries (relative names) of the previous output with this stem, from its manifest."""
    man = out_dir / f"{stem}.json"
    if not man.is_file():
        return []
    try:
        data = json.loads(man.read_text())
    except (OSError, json.JSONDecodeError):
        return []
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        return []
    return [e for e in data.get("files", []) if isinstance(e, str) and "/" not in e and e != ".."]


def killed_commit_entries(out_dir: Path, stem: str) -> set[str]:
    """Entries that a run killed while committing was moving (from its journal), so a partial
    output it left is recognised as real2sim's and replaced by the next run."""
    names: set[str] = set()
    for old in dead_entries(Path(out_dir), f".{stem}.old-*"):
        try:
            data = json.loads((old / JOURNAL).read_text())
        except (OSError, ValueError):
            continue
        if isinstance(data, list):
            names |= {e for e in data if isinstance(e, str) and "/" not in e and e != ".."}
    return names


def new_staging_dir(out_dir: Path, stem: str) -> Path:
    """A fresh temporary directory beside the output (same filesystem, so renames are atomic).

    Staging folders of killed runs (``.<stem>.tmp-PID-*``, process no longer alive) are removed
    first; their ``.<stem>.old-PID-*`` folders go after the next successful :func:`commit`.
    """
    _mkdir(out_dir)
    for stale in dead_entries(out_dir, f".{stem}.tmp-*"):
        shutil.rmtree(stale, ignore_errors=True)
    d = out_dir / f".{stem}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    try:
        d.mkdir()
    except OSError as e:
        raise OutputError(
            f"Cannot write in {out_dir}: {e.strerror or e}. Check that it is "
            "writable and has free space, or choose another --out."
        ) from None
    return d


def commit(staging: Path, out_dir: Path, stem: str, entries: list[str], last: str) -> None:
    """Move ``entries`` from ``staging`` into ``out_dir``; ``last`` (the main MJCF) goes last.

    Order, so that whenever ``last`` exists it belongs to a complete output: the previous
    output's MJCFs leave first (``last`` first of all), then its other entries; the new entries
    arrive with the MJCFs after the rest and ``last`` at the very end. On an error the previous
    output is put back. Entries that exist but belong to no previous output are refused
    (:func:`check_output_dir`).
    """
    check_output_dir(out_dir, stem, entries)
    old = out_dir / f".{stem}.old-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    old.mkdir()
    prev = (
        set(previous_entries(out_dir, stem)) | set(entries) | killed_commit_entries(out_dir, stem)
    )
    prev = [e for e in prev if (out_dir / e).exists() or (out_dir / e).is_symlink()]
    leave = sorted(prev, key=lambda e: (e != last, not e.endswith(".xml"), e))
    arrive = (
        [e for e in entries if e != last and not e.endswith(".xml")]
        + [e for e in entries if e != last and e.endswith(".xml")]
        + [last]
    )
    # journal: if this process is killed mid-way, the next run knows these names are ours
    (old / JOURNAL).write_text(json.dumps(sorted(set(leave) | set(arrive))))
    moved_out, moved_in = [], []
    restored = True
    try:
        for e in leave:
            os.rename(out_dir / e, old / e)
            moved_out.append(e)
        for e in arrive:
            os.rename(staging / e, out_dir / e)
            moved_in.append(e)
    except OSError as err:
        for e in reversed(moved_in):  # put the previous output back
            with contextlib.suppress(OSError):
                os.rename(out_dir / e, staging / e)
        for e in reversed(moved_out):
            try:
                os.rename(old / e, out_dir / e)
            except OSError:
                restored = False
        keep = "" if restored else f" The previous output was kept in {old}."
        raise OutputError(f"Could not move the output into {out_dir}: {err}.{keep}") from None
    else:  # the journals of killed commits are no longer needed
        for stale in dead_entries(out_dir, f".{stem}.old-*"):
            shutil.rmtree(stale, ignore_errors=True)
    finally:
        if restored:
            shutil.rmtree(old, ignore_errors=True)
        shutil.rmtree(staging, ignore_errors=True)


def publish(out_dir: Path, stem: str, stage: Callable[[Path], list[str]], last: str) -> None:
    """The whole transaction: lock ``out_dir/stem`` (:func:`output_lock`), let ``stage`` write
    the new output into a fresh staging folder (:func:`new_staging_dir`) and return its entry
    names, then :func:`commit` them with ``last`` (the main MJCF) last.

    If ``stage`` raises, the staging folder is removed and the previous output is untouched; an
    ``OSError`` while staging (disk full, permissions) becomes an :class:`OutputError` that says
    so, anything else propagates as it is.
    """
    with output_lock(out_dir, stem):
        staging = new_staging_dir(out_dir, stem)
        try:
            entries = stage(staging)
            commit(staging, out_dir, stem, entries, last=last)
        except OSError as e:  # disk full, permissions, ... while staging
            shutil.rmtree(staging, ignore_errors=True)
            raise OutputError(
                f"Cannot write the output in {out_dir}: {e}. Check free space "
                "and permissions, or choose another --out."
            ) from None
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write a single file via a temporary sibling and rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:6]}")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
