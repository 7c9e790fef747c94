"""Resumable stages: each finished stage leaves a small JSON record; a rerun skips it."""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any


def write_json_atomic(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=2, default=_plain))
    os.replace(tmp, path)


def _plain(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot store {type(value).__name__} in JSON")


class StageStore:
    """``run(name, fn)`` returns the stored result of a finished stage, or runs ``fn`` and stores it.

    A stage's work directory (``work_dir(name)``) is wiped before it runs, so a stage interrupted
    half-way is redone from its start, never continued from half-written files.
    """

    def __init__(self, root: Path):
        self.root = Path(root)
        self.records = self.root / "stages"
        self.ran: list[str] = []
        self.skipped: list[str] = []

    def _record(self, name: str) -> Path:
        return self.records / f"{name.replace('/', '__')}.json"

    def done(self, name: str) -> bool:
        return self._record(name).is_file()

    def result(self, name: str) -> Any:
        return json.loads(self._record(name).read_text())["result"]

    def work_dir(self, name: str) -> Path:
        return self.root / "work" / name

    def run(self, name: str, fn: Callable[[Path], Any]) -> Any:
        if self.done(name):
            self.skipped.append(name)
            return self.result(name)
        work = self.work_dir(name)
        shutil.rmtree(work, ignore_errors=True)
        work.mkdir(parents=True)
        start = time.perf_counter()
        result = fn(work)
        write_json_atomic(
            self._record(name), {"stage": name, "wall_s": time.perf_counter() - start, "result": result}
        )
        self.ran.append(name)
        return result

    def wall_s(self, name: str) -> float:
        return json.loads(self._record(name).read_text())["wall_s"]
