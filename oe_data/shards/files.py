"""Atomic file output for every tool: write to a temporary name, fsync, rename, fsync the folder; checksums."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import pyarrow as pa

from oe_data.errors import ShardError

TMP_SUFFIX = ".tmp"


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def fsync_tree(path: Path) -> None:
    """fsync a file, or every file and folder under a folder (what is renamed into place must be on disk)."""
    path = Path(path)
    if path.is_dir():
        for child in sorted(path.rglob("*")):
            if child.is_file():
                _fsync(child, os.O_RDONLY)
        for folder in [path, *sorted(p for p in path.rglob("*") if p.is_dir())]:
            _fsync(folder, os.O_RDONLY | os.O_DIRECTORY)
    else:
        _fsync(path, os.O_RDONLY)


def _fsync(path: Path, flags: int) -> None:
    fd = os.open(path, flags)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def commit(tmp: Path, path: Path) -> Path:
    """Move a fully written temporary (a file or a folder) onto `path`: fsync it, rename, fsync the parent folder.

    A folder already at `path` is replaced as a whole: a crash leaves a complete `path` or none, never a partial one.
    """
    tmp, path = Path(tmp), Path(path)
    fsync_tree(tmp)
    if tmp.is_dir() and path.is_dir():
        shutil.rmtree(path)
    os.replace(tmp, path)
    _fsync(path.parent, os.O_RDONLY | os.O_DIRECTORY)  # the rename itself is durable only once its folder is
    return path


@contextmanager
def atomic(path: Path) -> Iterator[Path]:
    """Yield a temporary name beside `path`; once the body has written it, `commit` it (fsync, rename, fsync).

    When the body or the fsync fails (disk full, an error in the data), the temporary is removed: nothing is left.
    Every file the tools write goes through here (or through `commit` for a file written over time).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + TMP_SUFFIX)
    try:
        yield tmp
        commit(tmp, path)
    except OSError as exc:  # disk full, read-only, quota: one line naming the file, nothing left behind
        tmp.unlink(missing_ok=True)
        raise ShardError(f"cannot be written ({exc.strerror or exc}); free space or choose another --out", path) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text(path: Path, text: str) -> Path:
    """Write `text` atomically."""
    with atomic(path) as tmp:
        tmp.write_text(text)
    return path


def write_table(path: Path, table: pa.Table) -> dict:
    """Write an Arrow IPC file atomically; return its shard entry (rows, bytes, sha256)."""
    with atomic(path) as tmp, pa.OSFile(str(tmp), "wb") as sink, pa.ipc.new_file(sink, table.schema) as writer:
        writer.write_table(table)
    return file_entry(path, table.num_rows)


def read_table(path: Path) -> pa.Table:
    """An Arrow IPC file, memory-mapped; ShardError when it is missing or not Arrow."""
    try:
        table = pa.ipc.open_file(pa.memory_map(str(path), "r")).read_all()
        table.validate(full=True)  # offsets and UTF-8: a damaged file fails here, not deep inside a reader
        return table
    except (OSError, pa.ArrowInvalid) as exc:
        raise ShardError(f"cannot be read as an Arrow IPC file ({exc}); it is damaged: convert again "
                         "(oe-data verify checks a whole shard set)", path) from None


def json_text(obj: object) -> str:
    """The bytes every JSON file here is written as: indented, sorted keys (the same data gives the same file)."""
    return json.dumps(obj, indent=1, sort_keys=True) + "\n"


def write_json(path: Path, obj: object) -> None:
    """Write `obj` atomically as json_text."""
    write_text(path, json_text(obj))


def file_entry(path: Path, rows: int) -> dict:
    return {"rows": rows, "bytes": path.stat().st_size, "sha256": sha256(path)}


