"""A run directory is one unit: built in a hidden sibling, moved into place when complete, one writer.

    check_run_target(out, overwrite)            # before any work: refuse a run that would be lost
    with run_directory(out, overwrite) as tmp:  # write everything under tmp
        ...                                     # on success tmp becomes out; on error it is removed

- Staging: everything is written into `.NAME.partial-PID` beside `out`; at the end it is renamed onto
  `out`. A kill at any point leaves the old run (or nothing) at `out`, never a mix of two runs.
- Replacing: an existing non-empty `out` is refused unless `overwrite`; with it, the old run is renamed
  to `.NAME.old-PID`, the new one into place, and the old one deleted. An empty existing folder is
  used as if absent.
- One writer: `.NAME.lock` (created exclusively, holding the writer's PID) refuses a second writer at
  once, naming the holder. A lock, partial or old folder whose PID no longer runs is a killed writer's
  leftover and is removed by the next writer; an old run whose replacement never arrived is put back.
- Training runs are the exception to staging: they are written in place, so that a killed run can
  `--resume` from its `last.pt`. They still take the lock (`exclusive_writer`), and
  `check_train_target` refuses to start a new run over an old one unless `--overwrite`, which clears
  the old run before the new one writes anything (so a run never mixes two).
"""
from __future__ import annotations

import atexit
import contextlib
import os
import shutil
from pathlib import Path
from typing import Iterator

from rctad.errors import UserError


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:      # someone else's live process
        return True
    return True


def _lock_path(out: Path) -> Path:
    return out.parent / f".{out.name}.lock"


def _holder(lock: Path) -> int | None:
    try:
        text = lock.read_text().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def check_run_target(out: str | Path, overwrite: bool, what: str = "--out") -> None:
    """Refuse, before any work, an `out` that another live writer holds or that already holds a run
    (a non-empty folder) when `overwrite` is off; and a path that is a file."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UserError(f"{what} '{out}' is a file; pass a folder path (it is created if absent)")
    holder = _holder(_lock_path(out))
    if holder is not None and holder != os.getpid() and pid_alive(holder):
        raise UserError(f"{what} '{out}' is being written by another rctad process (pid {holder}); "
                        f"wait for it to finish or pass another {what}")
    if not overwrite and out.is_dir() and any(out.iterdir()):
        raise UserError(f"{what} '{out}' already holds a run; pass --overwrite to replace it as a whole, "
                        f"or another {what}")


def remove_leftovers(out: Path) -> list[Path]:
    """Clear what killed writers of `out` left beside it: dead-PID locks, partial and old folders
    (an old run whose replacement never arrived goes back to `out`). Returns what was removed."""
    removed = []
    lock = _lock_path(out)
    holder = _holder(lock)
    if lock.exists() and (holder is None or not pid_alive(holder)):
        lock.unlink(missing_ok=True)
        removed.append(lock)
    for leftover in sorted(out.parent.glob(f".{out.name}.*")):
        kind, _, pid = leftover.name[len(out.name) + 2:].partition("-")
        if kind not in ("partial", "old") or not pid.isdigit() or not leftover.is_dir() or pid_alive(int(pid)):
            continue
        if kind == "old" and not out.exists():
            os.replace(leftover, out)               # killed between its two renames: the old run returns
            continue
        shutil.rmtree(leftover, ignore_errors=True)
        removed.append(leftover)
    return removed


_HELD: dict[Path, int] = {}   # lock files this process holds -> how many holders inside it


def _cannot_write(out: Path, what: str, err: OSError) -> UserError:
    """One line for a run folder whose lock cannot be made (read-only, full disk, a parent that is a file)."""
    return UserError(f"{what} '{out}' cannot be written ({err.strerror or err}); free space or pass a folder "
                     f"this user can write")


def _acquire(out: Path, what: str) -> Path:
    """Create `.NAME.lock` holding this PID (killed writers' leftovers cleared first); a live holder is
    refused at once, naming its PID."""
    lock = _lock_path(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)   # FileExistsError where a parent is a file
        remove_leftovers(out)
    except OSError as err:
        raise _cannot_write(out, what, err) from None
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        raise UserError(f"{what} '{out}' is being written by another rctad process (pid {_holder(lock)}); "
                        f"wait for it to finish or pass another {what}") from None
    except OSError as err:
        raise _cannot_write(out, what, err) from None
    try:
        os.write(fd, str(os.getpid()).encode())
    except OSError as err:   # a full disk: the lock is not kept half-written
        os.close(fd)
        lock.unlink(missing_ok=True)
        raise _cannot_write(out, what, err) from None
    os.close(fd)
    return lock


@contextlib.contextmanager
def exclusive_writer(out: Path, what: str = "--out") -> Iterator[None]:
    """Hold `.NAME.lock` beside `out` while the block runs; a live holder is refused at once. Re-entrant
    within one process (a command that took the lock at its start, `hold_run_lock`, writes under it)."""
    lock = _lock_path(Path(out)).absolute()
    if lock not in _HELD:
        _acquire(Path(out), what)
    _HELD[lock] = _HELD.get(lock, 0) + 1
    try:
        yield
    finally:
        _HELD[lock] -= 1
        if not _HELD[lock]:
            del _HELD[lock]
            lock.unlink(missing_ok=True)


def hold_run_lock(out: str | Path, what: str = "--out") -> None:
    """The lock rule: a command that writes a run folder (eval, ablate, grid, baseline, bench, export,
    train) takes `out`'s lock at its start, before torch, the data or the model load, and holds it
    until the process exits; a second writer is refused at once, naming this one's PID. Under torchrun
    a rank other than 0 (RANK in the environment, as `runtime.distributed.launched_as_main`) writes
    nothing and takes no lock."""
    if not str(out).strip():
        raise UserError(f"{what} is empty; pass a folder path (it is created if absent)")
    if int(os.environ.get("RANK", "0") or 0) != 0:
        return
    lock = _lock_path(Path(out)).absolute()
    if lock in _HELD:
        return
    holder = exclusive_writer(Path(out), what)
    holder.__enter__()
    atexit.register(holder.__exit__, None, None, None)


@contextlib.contextmanager
def run_directory(out: str | Path, overwrite: bool = False, *, what: str = "--out",
                  enabled: bool = True) -> Iterator[Path]:
    """Yield the staging folder of `out` (module docstring); `enabled=False` (a rank that writes
    nothing) yields `out` itself and does nothing else."""
    out = Path(out)
    if not enabled:
        yield out
        return
    out.parent.mkdir(parents=True, exist_ok=True)
    remove_leftovers(out)
    check_run_target(out, overwrite, what)
    with exclusive_writer(out, what):
        staging = out.parent / f".{out.name}.partial-{os.getpid()}"
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir()
        try:
            yield staging
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise
        _move_into_place(staging, out)


def _move_into_place(staging: Path, out: Path) -> None:
    if out.is_dir() and not any(out.iterdir()):
        out.rmdir()
    if not out.exists():
        os.replace(staging, out)
        return
    old = out.parent / f".{out.name}.old-{os.getpid()}"
    os.replace(out, old)
    os.replace(staging, out)
    shutil.rmtree(old, ignore_errors=True)


TRAINING_FILES = ("config.toml", "last.pt", "final.pt", "stage1.pt", "metrics.jsonl", "summary.json")


def check_train_target(out: str | Path, resume: bool, overwrite: bool, *, writer: bool = True) -> None:
    """Refuse, before any work, to start a training run over another (a folder holding any of
    TRAINING_FILES) unless `overwrite`; `--resume` continues the run that is there. A process that
    will not write the run (`writer=False`: a DDP rank other than 0) checks the arguments only."""
    out = Path(out)
    if resume and overwrite:
        raise UserError("--resume continues the run in --out and --overwrite replaces it; pass one of them")
    if not writer:
        return
    check_run_target(out, overwrite=True)   # a file, or a live writer
    if resume or overwrite or not out.is_dir():
        return
    found = [name for name in TRAINING_FILES if (out / name).exists()]
    if found:
        raise UserError(f"--out '{out}' already holds a training run ({', '.join(found)}); pass --resume to "
                        f"continue it, --overwrite to replace it, or another --out")


def clear_run(out: str | Path) -> None:
    """Empty `out` (an --overwrite of a training run, once every check has passed)."""
    out = Path(out)
    if out.is_dir():
        shutil.rmtree(out)
