"""Write a directory elsewhere, then move it into place: an interrupted write leaves nothing half-done."""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Iterator
from pathlib import Path


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_partials(final: Path) -> None:
    """Remove partial directories left beside ``final`` by writers that were killed."""
    for partial in final.parent.glob(f".{final.name}.partial-*"):
        pid = partial.name.rsplit("-", 1)[-1]
        if pid.isdigit() and not _pid_alive(int(pid)):
            shutil.rmtree(partial, ignore_errors=True)


def check_output_root(root: Path, overwrite: bool, flag: str = "--root") -> None:
    if root.exists() and not overwrite:
        raise FileExistsError(f"{flag}={root} already exists; pass --overwrite=true to replace it")


@contextlib.contextmanager
def atomic_directory(final: str | os.PathLike, overwrite: bool = False, flag: str = "--root") -> Iterator[Path]:
    """Yield a fresh partial directory beside ``final``; on success it replaces ``final``.

    On any exception (Ctrl-C included) the partial directory is removed and ``final`` is left as it
    was. A killed writer leaves only a hidden ``.NAME.partial-PID`` that the next writer removes.
    """
    final = Path(final).absolute()
    check_output_root(final, overwrite, flag)
    final.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_partials(final)
    partial = final.parent / f".{final.name}.partial-{os.getpid()}"
    shutil.rmtree(partial, ignore_errors=True)
    try:
        yield partial
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    if final.exists():
        old = final.parent / f".{final.name}.old-{os.getpid()}"
        os.replace(final, old)
        os.replace(partial, final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(partial, final)
