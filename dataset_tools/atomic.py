"""Write a directory elsewhere, then move it into place: an interrupted write leaves nothing half-done."""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

from policies.repadapt.checkpointing import pid_alive  # one liveness check for every writer


def remove_stale_partials(final: Path) -> None:
    """Remove partial directories left beside ``final`` by writers that were killed."""
    for partial in final.parent.glob(f".{final.name}.partial-*"):
        pid = partial.name.rsplit("-", 1)[-1]
        if pid.isdigit() and not pid_alive(int(pid)):
            shutil.rmtree(partial, ignore_errors=True)


def check_output_root(root: Path, overwrite: bool, flag: str = "--root") -> None:
    """Refuse an existing ``root`` unless ``overwrite``; even then, replace only a dataset or an empty
    directory (``--root=. --overwrite=true`` must not wipe a working directory)."""
    if not root.exists():
        return
    if not overwrite:
        raise FileExistsError(f"{flag}={root} already exists; pass --overwrite=true to replace it")
    if not root.is_dir():
        raise FileExistsError(f"{flag}={root} is a file, not a dataset directory; not replacing it")
    if not (root / "meta" / "info.json").is_file() and any(root.iterdir()):
        raise FileExistsError(
            f"{flag}={root} is a directory that holds no LeRobot dataset (no meta/info.json): "
            "--overwrite=true replaces only a dataset; not replacing it"
        )


class Staging:
    """The partial directory being written, and what must be closed before it is thrown away."""

    def __init__(self, path: Path):
        self.path = path
        self._closers: list = []

    def close_on_abort(self, closer) -> None:
        """Register e.g. a LeRobot dataset's ``finalize``: its writer flushes files when collected,
        which would otherwise re-create the partial directory after it was removed."""
        self._closers.append(closer)

    def abort(self) -> None:
        for closer in self._closers:
            with contextlib.suppress(Exception):
                closer()
        shutil.rmtree(self.path, ignore_errors=True)


@contextlib.contextmanager
def atomic_directory(
    final: str | os.PathLike, overwrite: bool = False, flag: str = "--root"
) -> Iterator[Staging]:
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
    staging = Staging(partial)
    try:
        yield staging
    except BaseException:
        staging.abort()
        raise
    if final.exists():
        old = final.parent / f".{final.name}.old-{os.getpid()}"
        os.replace(final, old)
        os.replace(partial, final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(partial, final)
