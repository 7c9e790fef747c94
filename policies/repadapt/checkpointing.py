"""Checkpoints that survive a kill at any moment, and the non-finite-loss stop (issue 7, faults).

LeRobot's ``save_checkpoint`` writes ``checkpoints/NNNNNN/`` file by file in place, and
``update_last_checkpoint`` unlinks ``checkpoints/last`` before it makes the new link: a process
killed in between leaves no ``last`` (nothing for ``--resume=true`` to find), and one killed while
writing leaves a half-written step directory that looks like a checkpoint. Here a step directory
is written as ``checkpoints/.NNNNNN.partial-PID`` with LeRobot's own writer, renamed to
``NNNNNN`` when complete, and ``last`` is replaced by a new link in one ``rename``; both renames
are atomic on POSIX file systems, so at every moment ``last`` names a complete checkpoint (or
does not exist yet). Left-overs of killed writers are hidden names ending in ``-PID`` that the
next save removes. This protects against the process being killed, not against power loss (no
``fsync``).

``policies`` imports neither ``dataset_tools`` nor ``eval`` (see README, Layout), so
:func:`pid_alive` lives here and ``dataset_tools.atomic`` uses it too.
"""

from __future__ import annotations

import math
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import torch

LAST = "last"  # lerobot.utils.constants.LAST_CHECKPOINT_LINK


def pid_alive(pid: int) -> bool:
    """Whether a process of this id runs on this machine."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_partials(checkpoints: Path) -> None:
    """Remove the ``.NAME.partial-PID`` / ``.NAME.old-PID`` / ``.last.tmp-PID`` of dead writers."""
    if not checkpoints.is_dir():
        return
    for path in checkpoints.glob(".*-*"):
        kind, _, pid = path.name.rpartition("-")
        if not (pid.isdigit() and kind.endswith((".partial", ".old", ".tmp"))) or pid_alive(int(pid)):
            continue
        if path.is_symlink() or path.is_file():
            path.unlink(missing_ok=True)
        else:
            shutil.rmtree(path, ignore_errors=True)


def holds_no_checkpoint(output_dir: Path) -> bool:
    """Whether ``output_dir`` holds nothing but left-overs of a run killed before its first checkpoint."""
    checkpoints = output_dir / "checkpoints"
    if any(p.name != "checkpoints" for p in output_dir.iterdir()):
        return False
    if not checkpoints.exists():
        return True
    remove_stale_partials(checkpoints)
    return checkpoints.is_dir() and not any(checkpoints.iterdir())


def point_last_at(checkpoint_dir: Path) -> None:
    """Make ``checkpoints/last`` a relative link to ``checkpoint_dir`` in one rename."""
    tmp = checkpoint_dir.parent / f".{LAST}.tmp-{os.getpid()}"
    tmp.unlink(missing_ok=True)
    tmp.symlink_to(checkpoint_dir.name)
    os.replace(tmp, checkpoint_dir.parent / LAST)


def write_checkpoint_atomically(checkpoint_dir: Path, write: Callable[[Path], None]) -> None:
    """``write(partial_dir)`` a whole checkpoint beside ``checkpoint_dir``, then move it into place
    and point ``last`` at it. Killed at any point, ``last`` still names the previous checkpoint."""
    checkpoints = checkpoint_dir.parent
    checkpoints.mkdir(parents=True, exist_ok=True)
    remove_stale_partials(checkpoints)
    pid = os.getpid()
    partial = checkpoints / f".{checkpoint_dir.name}.partial-{pid}"
    shutil.rmtree(partial, ignore_errors=True)
    write(partial)
    if checkpoint_dir.exists():  # a resumed run passing a step whose checkpoint was written already
        old = checkpoints / f".{checkpoint_dir.name}.old-{pid}"
        os.replace(checkpoint_dir, old)
        os.replace(partial, checkpoint_dir)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(partial, checkpoint_dir)
    point_last_at(checkpoint_dir)


class NonFiniteLossError(RuntimeError):
    """Training met a NaN or infinite loss (or weights) and stopped; no checkpoint was written for it."""


def last_checkpoint_note(output_dir: Path) -> str:
    """Where the last good checkpoint is, for the error message of a stopped run."""
    last = output_dir / "checkpoints" / LAST
    if last.is_dir():
        return f"the last good checkpoint is kept: {last} -> {last.resolve().name}"
    return "no checkpoint had been written yet"


def check_finite_loss(value: float, logs: dict[str, float], step: int, output_dir: Path) -> None:
    """Stop with a message naming the step when the loss of optimizer step ``step`` is NaN or inf.

    Checked before the step's backward pass and update, so the weights in memory and every
    checkpoint already written stay as they were.
    """
    if math.isfinite(value):
        return
    terms = ", ".join(f"{k}={v:.4g}" for k, v in logs.items())
    raise NonFiniteLossError(
        f"the loss is {value} at step {step} ({terms}); training stopped before that step's update, "
        f"{last_checkpoint_note(output_dir)}. Lower --policy.optimizer_lr or check the dataset for "
        "NaN/inf values"
    )


def check_finite_weights(module: torch.nn.Module, step: int, output_dir: Path) -> None:
    """Refuse to checkpoint weights that hold NaN or inf (the loss was finite, the update was not)."""
    bad = [name for name, p in module.named_parameters() if not bool(torch.isfinite(p).all())]
    if bad:
        raise NonFiniteLossError(
            f"the weights {bad[:3]} hold NaN/inf after step {step}; training stopped without writing "
            f"that checkpoint, {last_checkpoint_note(output_dir)}. Lower --policy.optimizer_lr"
        )
