"""One run per output directory: a lock file naming its holder, which a killed run does not leave stuck."""

from __future__ import annotations

import contextlib
import json
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path

from dataset_tools.atomic import pid_alive


@contextlib.contextmanager
def output_lock(output_dir: Path) -> Iterator[None]:
    """Hold ``output_dir/.lock`` for the block; refuse if a live process holds it already."""
    output_dir.mkdir(parents=True, exist_ok=True)
    path = output_dir / ".lock"
    me = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.time()}
    while True:
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            try:
                holder = json.loads(path.read_text())
            except (OSError, json.JSONDecodeError):
                holder = {}
            pid = holder.get("pid")
            if isinstance(pid, int) and holder.get("host") == me["host"] and not pid_alive(pid):
                path.unlink(missing_ok=True)  # left by a killed run
                continue
            if not holder:
                path.unlink(missing_ok=True)
                continue
            raise RuntimeError(
                f"--output_dir={output_dir} is in use by another repadapt-experiment "
                f"(pid {pid} on {holder.get('host')}, started {time.ctime(holder.get('started', 0))}); "
                f"wait for it or remove {path} if that process is gone"
            ) from None
        with os.fdopen(fd, "w") as f:
            json.dump(me, f)
        break
    try:
        yield
    finally:
        path.unlink(missing_ok=True)
