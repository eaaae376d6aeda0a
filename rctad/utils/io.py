"""Atomic writes, the one helper every writer uses: a temp file in the destination directory, flushed,
given the mode a plain `open()` would give (0666 less the umask; mkstemp makes 0600), then renamed over
the target, so a killed process never leaves a half-written result. On failure the temp file is removed.

    atomic_write_bytes / _text / _json(path, data)      # data in memory
    with atomic_path(path) as tmp: writer(tmp)           # writers that need a file name (savefig, imwrite)
"""
from __future__ import annotations

import contextlib
import errno
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Iterator

_UMASK = os.umask(0)
os.umask(_UMASK)
FILE_MODE = 0o666 & ~_UMASK   # what open() gives a new file


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temp path beside `path` (ending in `suffix`, default the target's own suffix, so writers
    that pick a format by extension work); when the block ends without error it is synced, given
    FILE_MODE and renamed over `path`; otherwise it is removed."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent,
                                    suffix=(path.suffix if suffix is None else suffix) or ".tmp")
    except OSError as err:
        raise _write_error(path, err) from None
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except OSError as err:
        if err.errno in _STORAGE_ERRORS:
            raise _write_error(path, err) from None
        raise
    finally:
        tmp.unlink(missing_ok=True)


_STORAGE_ERRORS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EFBIG}


def _write_error(path: Path, err: OSError):
    """One line for an output that cannot be written (full disk, read-only, no such folder); the old
    file at `path`, if any, is left as it was."""
    from rctad.errors import UserError
    return UserError(f"cannot write '{path}': {err.strerror or err}; free space or pass an output path "
                     f"this user can write (nothing was replaced)")


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    with atomic_path(path, ".tmp") as tmp:
        tmp.write_bytes(data)
    return Path(path)


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, obj: Any) -> Path:
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False, default=_jsonable) + "\n")


def _jsonable(x: Any) -> Any:
    """numpy scalars and arrays inside results become plain JSON numbers and lists."""
    if hasattr(x, "tolist"):
        return x.tolist()
    raise TypeError(f"{type(x).__name__} is not JSON serialisable")


def check_writable_dir(path: str | Path, what: str) -> None:
    """Refuse, before any work, an output folder that is a file or that this user cannot create or
    write (its nearest existing ancestor is checked when it does not exist yet)."""
    from rctad.errors import UserError

    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UserError(f"{what} '{path}' is a file; pass a folder path (it is created if absent)")
    probe = nearest_existing(path)
    if probe.exists() and not probe.is_dir():
        raise UserError(f"{what} '{path}' lies under '{probe}', which is a file; pass another folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise UserError(f"{what} '{path}' cannot be written ('{probe}' is read-only for this user); pass another folder")


def check_writable_file(path: str | Path, what: str) -> None:
    """Refuse, before any work, an output file that is a folder, lies under a file, or whose folder
    this user cannot create or write."""
    from rctad.errors import UserError

    path = Path(path)
    if str(path).strip() == "":
        raise UserError(f"{what} is empty; pass a file path")
    if path.is_dir():
        raise UserError(f"{what} '{path}' is a folder; pass a file path such as {path / 'metrics.json'}")
    check_writable_dir(path.parent, f"the folder of {what}")


def check_free_space(path: str | Path, need_bytes: int, what: str) -> None:
    """Refuse, before the work, an output whose file system has less than `need_bytes` free."""
    import shutil

    from rctad.errors import UserError

    free = shutil.disk_usage(nearest_existing(Path(path))).free
    if free < need_bytes:
        raise UserError(f"{what} '{path}' has {free / 2**20:.0f} MiB free, and this run needs about "
                        f"{need_bytes / 2**20:.0f} MiB; free space or pass another {what}")


def nearest_existing(path: Path) -> Path:
    """`path` itself or its nearest ancestor that exists (what an output folder will be created in)."""
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def check_checkpoint_file(path: str | Path) -> Path:
    """A checkpoint argument that names no file (missing, or a folder) refused in one line, before
    torch loads (rctad/runtime/checkpoint.py reads the file)."""
    from rctad.errors import UserError

    path = Path(path)
    if path.is_dir():
        raise UserError(f"checkpoint '{path}' is a folder; pass a file in it such as {path / 'final.pt'}")
    if not path.is_file():
        raise UserError(f"checkpoint '{path}' does not exist; pass a file written by `rctad train`")
    return path
