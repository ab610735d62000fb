"""An output folder owned by one run: its kind and resume identity, a lock naming the holder, only our own files removed.

States of a folder, read in this order:
- a manifest whose "kind" is ours: complete (the manifest is every writer's commit point);
- a pending marker of our kind: an interrupted run of ours (it holds nothing that looks complete);
- empty or missing: fresh;
- anything else (a user's files, another tool's or another kind's manifest): foreign, never written into.

`Claim.resume` is the identity check of a resumable writer (convert); the run folders of `oe-bench eval` and
`oe-train` keep their identity in run.json and check it with `read_identity`, `identity_diff` and
`refuse_differences`, so every tool names what differs in the same one line.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import socket
import sys
import time
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

from oe_data.errors import ConfigError, OEWarning, ShardError
from oe_data.shards.files import TMP_SUFFIX, write_json

PENDING = ".oe-pending.json"  # {"kind", "identity"}: written when a run starts writing, removed after its commit
LOCK = ".oe-lock.json"  # {"pid", "host", "started", "command"} of the run holding the folder (flock-ed while held)
OWN_NAMES = (PENDING, LOCK)


@dataclass
class Claim:
    """An output folder of one run; `state` is fresh | interrupted | complete, `manifest` the complete one."""

    path: Path
    kind: str
    what: str
    state: str
    manifest: dict | None = None
    pending: dict | None = None
    created: bool = False
    _fd: int | None = field(default=None, repr=False)

    def lock(self) -> None:
        """Take the folder's lock (creating the folder) and check that its state is still the one seen."""
        if self._fd is not None:
            return
        self.path.mkdir(parents=True, exist_ok=True)
        self._fd = _acquire(self.path)
        now = inspect(self.path, self.kind, self.what)
        if now.state != self.state:
            raise ConfigError(f"changed while this run prepared (it is now {now.state}); run the command again",
                              self.path)

    def release(self) -> None:
        if self._fd is not None:
            os.unlink(self.path / LOCK)
            os.close(self._fd)
            self._fd = None
        if self.created and self.path.is_dir() and not any(self.path.iterdir()):
            self.path.rmdir()  # a run refused before writing anything leaves no folder behind

    def start(self, identity: dict, remove: Iterable[str] = ()) -> None:
        """Mark the folder as being written (before any output), then decommit and remove our listed old files."""
        self.lock()
        write_json(self.path / PENDING, {"kind": self.kind, "identity": identity})
        manifest_path = self.path / "manifest.json"
        if self.state == "complete":
            manifest_path.unlink(missing_ok=True)  # decommit first: a half-replaced folder is never readable
        root = self.path.resolve()
        for rel in remove:
            target = (self.path / rel).resolve()
            if target.is_file() and root in target.parents:  # never outside the folder, never a folder
                target.unlink()
        remove_own_temporaries(self.path)

    def commit(self, cleanup: Iterable[str] = ()) -> None:
        """After the manifest is written: drop the pending marker and our bookkeeping folders."""
        for rel in cleanup:
            shutil.rmtree(self.path / rel, ignore_errors=True)
        (self.path / PENDING).unlink(missing_ok=True)

    def tidy(self, cleanup: Iterable[str] = ()) -> None:
        """A complete folder found again: remove what a run stopped between its commit and its clean-up left."""
        remove_own_temporaries(self.path)
        self.commit(cleanup)

    def resume(self, identity: dict, resume: bool, run: str, cleanup: Iterable[str] = ()) -> bool:
        """Check a resumable writer's identity against the folder's: True when it already holds this complete
        output (found again on --resume, tidied); ShardError, naming what differs, when it may not be written."""
        if self.state == "complete":
            before = self.manifest.get("identity") or {}
            if resume and before == identity:
                self.tidy(cleanup)
                return True
            diff = identity_diff(before, identity)
            raise ShardError(f"already holds a complete {self.what}" + (f" that differs in {', '.join(diff)}" if diff
                             else "") + "; choose another --out or delete it", self.path)
        if self.state == "interrupted":
            if not resume:
                raise ShardError(f"holds an interrupted {run}; pass --resume to continue it, or delete the folder",
                                 self.path)
            diff = identity_diff(self.pending.get("identity") or {}, identity)
            if diff:
                raise ShardError(f"holds an interrupted {run} that differs in {', '.join(diff)}; cannot --resume it: "
                                 "rerun with the same source, config and environment, or use another --out", self.path)
        return False


def _read_json(path: Path) -> object:
    try:
        return _safe_json(path.read_bytes())
    except OSError:
        return None


def identity_diff(before: dict, now: dict, prefix: str = "") -> list[str]:
    """Dotted names of the entries that differ between two identities (nested dicts compared entry by entry)."""
    out = []
    for key in sorted(set(before) | set(now)):
        a, b = before.get(key), now.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            out += identity_diff(a, b, f"{prefix}{key}.")
        elif a != b:
            out.append(f"{prefix}{key} ({a!r} -> {b!r})" if not isinstance(a, (dict, list)) else f"{prefix}{key}")
    return out


def read_identity(path: Path, what: str) -> dict:
    """The JSON object a run folder keeps its identity in (e.g. run.json); ConfigError when it cannot be read."""
    try:
        data = json.loads(Path(path).read_text())
        if not isinstance(data, dict):
            raise ValueError("not a JSON object")
    except (OSError, ValueError) as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise ConfigError(f"cannot be read as a {what} ({exc}); use another --out", path) from None
    return data


def refuse_differences(diff: list[str], path: Path, what: str) -> None:
    """--resume of a run that differs from the folder's in `diff` (names from identity_diff): a ConfigError."""
    if diff:
        raise ConfigError(f"--resume: {what} differs from the one in the folder in {', '.join(diff)}; use the same "
                          "settings or another --out", path)


def is_empty(path: Path) -> bool:
    """Missing, or an empty folder (a path that is a file is not empty)."""
    path = Path(path)
    return not path.exists() or (path.is_dir() and not any(path.iterdir()))


def listed_files(manifest: object) -> list[str]:
    """Every relative file path a manifest lists (any "path" entry at any depth): the files its run wrote."""
    if isinstance(manifest, dict):
        own = [manifest["path"]] if isinstance(manifest.get("path"), str) and not Path(manifest["path"]).is_absolute() else []
        return own + [p for key, v in manifest.items() if key != "path" for p in listed_files(v)]
    if isinstance(manifest, list):
        return [p for v in manifest for p in listed_files(v)]
    return []


def remove_own_temporaries(root: Path) -> None:
    """Remove the temporaries our atomic writes leave when stopped (only inside a folder that is ours)."""
    for tmp in root.rglob(f"*{TMP_SUFFIX}"):
        if tmp.is_file():
            tmp.unlink()


def inspect(path: Path, kind: str, what: str) -> Claim:
    """The state of `path` for a writer of `kind`; ConfigError for a file, a foreign folder or another kind's manifest."""
    if path.exists() and not path.is_dir():
        raise ConfigError("output path exists and is not a directory; choose another --out", path)
    manifest_path = path / "manifest.json"
    if manifest_path.exists():
        manifest = _read_json(manifest_path)
        found = manifest.get("kind") if isinstance(manifest, dict) else None
        if found != kind:
            label = f"a manifest of kind {found!r}" if found else "a manifest.json this tool did not write"
            raise ConfigError(f"holds {label}, not a {what}; it is never replaced: choose another --out", path)
        return Claim(path, kind, what, "complete", manifest=manifest)
    pending = _read_json(path / PENDING)
    if isinstance(pending, dict) and pending.get("kind") == kind:
        return Claim(path, kind, what, "interrupted", pending=pending)
    if path.is_dir() and any(p.name not in OWN_NAMES for p in path.iterdir()):
        raise ConfigError(f"exists, is not empty and holds no {what} of this tool; choose another --out", path)
    return Claim(path, kind, what, "fresh")


# -- the lock ------------------------------------------------------------------------------------------------------


def _holder() -> dict:
    command = " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]) if sys.argv else "python"
    return {"pid": os.getpid(), "host": socket.gethostname(), "command": command,
            "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def _describe(holder: object) -> str:
    if not isinstance(holder, dict):
        return "an unknown process"
    return f"pid {holder.get('pid')} on {holder.get('host')} since {holder.get('started')} ({holder.get('command')})"


def _acquire(path: Path) -> int:
    """flock `path` (created if needed) and write our holder into it; ConfigError naming the holder when taken."""
    lock = path / LOCK
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise ConfigError(f"is in use by another run: {_describe(_read_json(lock))}; "
                              "wait for it to finish or choose another --out", path) from None
        try:
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # the holder removed the file while we waited for it: lock the new one
    previous = os.pread(fd, 1 << 16, 0)
    if previous:
        # flock dies with its process: content without a live lock is a run that was killed.
        warnings.warn(f"{path}: took over the stale lock of {_describe(_safe_json(previous))}", OEWarning, stacklevel=3)
    os.ftruncate(fd, 0)
    os.pwrite(fd, json.dumps(_holder(), sort_keys=True).encode(), 0)
    os.fsync(fd)
    return fd


def _safe_json(data: bytes) -> object:
    """Parsed JSON, or None for anything unreadable (a torn or foreign file)."""
    try:
        return json.loads(data)
    except ValueError:
        return None


@contextmanager
def claim(path: str | Path, kind: str, what: str, lock: bool = True) -> Iterator[Claim]:
    """Yield the state of `path` for one run of a writer of `kind`, locked at once or (lock=False) at `start`.

    Deferring the lock lets a run check all its input before it creates anything; the state is read again
    under the lock. The lock is released and removed afterwards, and a folder we created but left empty goes too.
    """
    path = Path(path)
    state = inspect(path, kind, what)  # refuse a file or a foreign folder before creating anything in it
    state.created = not path.exists()
    try:
        if lock:
            state.lock()
        yield state
    finally:
        state.release()
