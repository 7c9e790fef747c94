"""Range checks shared by the protocol's configurations, with the one-line messages the CLIs print."""

from __future__ import annotations

from collections.abc import Iterable


def require_at_least(cfg: object, flags: Iterable[str], minimum: int) -> None:
    """``--flag must be >= minimum, got X`` for the first of ``flags`` below ``minimum``."""
    for flag in flags:
        value = getattr(cfg, flag)
        if value < minimum:
            raise ValueError(f"--{flag} must be >= {minimum}, got {value}")


def require_probability(flag: str, value: float) -> None:
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"--{flag} must lie in [0, 1], got {value}")
