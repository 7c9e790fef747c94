"""One row per method from repadapt-experiment's results.json: the headline numbers of RESULTS.md.

    .venv/bin/python benchmarks/pair_summary.py benchmarks/window/results.json [more results.json]

Prints, per file, a markdown table: seeds, source success before adaptation, target success
after, source success after and the deterioration (mean ± std over seeds), and each seed's
values in the last column (target after / deterioration).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from eval.protocol.config import get_method
from eval.protocol.report import _collect

COLUMNS = ("source_success_before", "target_success_after", "source_success_after", "deterioration_points")


def _cell(row: dict | None) -> str:
    return "—" if not row else f"{row['mean']:.1f} ± {row['std']:.1f}"


def summary_lines(results: dict) -> list[str]:
    lines = [
        "| method | seeds | source before % | target after % | source after % | deterioration (points) "
        "| per seed: target % / deterioration |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for method, row in results["summary"].items():
        target = _collect(results, method, ("target_after", "success_rate"))
        drop = _collect(results, method, ("deterioration_points",))
        seeds = max((row[c]["n"] for c in COLUMNS if row.get(c)), default=0)
        per_seed = ", ".join(f"{100 * t:.0f} / {d:.0f}" for t, d in zip(target, drop, strict=False))
        cells = " | ".join(_cell(row.get(c)) for c in COLUMNS)
        lines.append(f"| {get_method(method).label} | {seeds} | {cells} | {per_seed} |")
    return lines


def main() -> None:
    for path in sys.argv[1:]:
        results = json.loads(Path(path).read_text())
        print(f"{results['pair']} ({path})")
        print("\n".join(summary_lines(results)))
        print()


if __name__ == "__main__":
    main()
