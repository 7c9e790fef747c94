"""One run per output directory: a lock file naming its holder, which a killed run does not leave stuck.

Issue 7: two runs pointed at the same ``--output_dir`` must not both write it, and the second must
say which run holds it. The lock is an exclusive ``flock`` on ``output_dir/.lock``, which the
kernel drops when its holder exits in any way (SIGKILL included), so a killed run never leaves it
stuck and no process-id guess is needed (a reused pid cannot keep it either). The file holds the
holder's pid, host and start time for the refusal message; it is rewritten by each new holder and
removed (while still locked) when the holder finishes. Taking the lock checks, after ``flock``
succeeds, that the path still names the locked file, so a holder removing it at the same moment
cannot let two runs in.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path


def _holder(path: Path) -> dict:
    try:
        holder = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}
    return holder if isinstance(holder, dict) else {}


@contextlib.contextmanager
def output_lock(output_dir: Path) -> Iterator[None]:
    """Hold ``output_dir/.lock`` for the block; refuse, naming the holder, if a live run holds it."""
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    path = output_dir / ".lock"
    while True:
        fd = os.open(path, os.O_CREAT | os.O_RDWR, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            holder = _holder(path)
            started = holder.get("started")
            when = time.ctime(started) if isinstance(started, int | float) else "at an unknown time"
            raise RuntimeError(
                f"--output_dir={output_dir} is in use by another repadapt-experiment "
                f"(pid {holder.get('pid', '?')} on {holder.get('host', '?')}, started {when}); "
                "wait for it to finish or stop it, or use another --output_dir"
            ) from None
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # the previous holder removed the file between our open and flock: retry
    try:
        me = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.time()}
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(me).encode(), 0)
        yield
    finally:
        path.unlink(missing_ok=True)
        os.close(fd)
