"""Evaluation seeds: consecutive from ``--seed``, skipping every seed a demonstration used."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field


@dataclass
class SeedPlan:
    """The seeds to evaluate with and the demonstration seeds passed over to get them."""

    seeds: list[int]
    skipped: list[int] = field(default_factory=list)
    demo_seed_count: int = 0
    demo_seed_sources: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {
            "first": self.seeds[0] if self.seeds else None,
            "last": self.seeds[-1] if self.seeds else None,
            "skipped_demo_seeds": self.skipped,
            "demo_seed_count": self.demo_seed_count,
            "demo_seed_sources": self.demo_seed_sources,
        }


def plan_seeds(
    start: int, num_episodes: int, demo_seeds: Iterable[int] = (), sources: list[str] | None = None
) -> SeedPlan:
    """``num_episodes`` seeds ``start, start+1, ...`` with the demonstration seeds left out."""
    demo = {int(s) for s in demo_seeds}
    seeds: list[int] = []
    skipped: list[int] = []
    candidate = start
    while len(seeds) < num_episodes:
        (skipped if candidate in demo else seeds).append(candidate)
        candidate += 1
    return SeedPlan(seeds, skipped, len(demo), list(sources or []))
