"""Writing outputs so that a reader sees the previous output or the new one, never a mix.

Everything is first written into a temporary sibling directory, compiled again there, and only
then renamed into place; the files of the previous output (as listed by its manifest) are moved
aside first. A lock file makes a second concurrent writer to the same output refuse.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import uuid
from pathlib import Path

from real2sim.errors import OutputError

MANIFEST_FORMAT = "real2sim-scene"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextlib.contextmanager
def output_lock(out_dir: Path, stem: str):
    """Exclusive lock on ``out_dir/stem``; a concurrent writer gets OutputError.

    A lock left by a killed process (its pid no longer alive) is taken over.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    lock = out_dir / f".{stem}.lock"
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            os.write(fd, str(os.getpid()).encode())
            os.close(fd)
            break
        except FileExistsError:
            try:
                pid = int(lock.read_text().strip() or 0)
            except (OSError, ValueError):
                pid = 0
            if pid and _pid_alive(pid):
                raise OutputError(f"Another real2sim process (pid {pid}) is writing "
                                  f"{out_dir / stem}.*; wait for it or choose another --out.") from None
            lock.unlink(missing_ok=True)  # stale lock of a killed run
    else:
        raise OutputError(f"Cannot lock {lock}.")
    try:
        yield
    finally:
        lock.unlink(missing_ok=True)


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


def new_staging_dir(out_dir: Path, stem: str) -> Path:
    """A fresh temporary directory beside the output (same filesystem, so renames are atomic)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    for stale in out_dir.glob(f".{stem}.tmp-*"):
        pid = stale.name.split("-")[-2] if stale.name.count("-") >= 2 else ""
        if pid.isdigit() and not _pid_alive(int(pid)):
            shutil.rmtree(stale, ignore_errors=True)
    d = out_dir / f".{stem}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    d.mkdir()
    return d


def commit(staging: Path, out_dir: Path, stem: str, entries: list[str], last: str) -> None:
    """Move ``entries`` from ``staging`` into ``out_dir``; ``last`` (the main MJCF) goes last.

    The previous output's entries are moved aside first and deleted after.
    """
    old = out_dir / f".{stem}.old-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    old.mkdir()
    try:
        for e in sorted(set(previous_entries(out_dir, stem)) | set(entries)):
            if (out_dir / e).exists() or (out_dir / e).is_symlink():
                os.rename(out_dir / e, old / e)
        order = [e for e in entries if e != last] + [last]
        for e in order:
            os.rename(staging / e, out_dir / e)
    except OSError as err:
        raise OutputError(f"Could not move the output into {out_dir}: {err}") from None
    finally:
        shutil.rmtree(old, ignore_errors=True)
        shutil.rmtree(staging, ignore_errors=True)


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
