"""``repadapt-experiment``: one command for the paper's protocol on a task pair.

    repadapt-experiment --pair=pendulum-cartpole --output_dir=DIR [--seeds="[0,1,2]"] [--review_prob=0.1]

Running the same command again resumes: finished stages are not redone.
"""

from __future__ import annotations

import logging
import sys

import draccus

from eval.protocol.config import ExperimentConfig


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        cfg = draccus.parse(config_class=ExperimentConfig, args=argv, prog="repadapt-experiment")
    except Exception as err:  # draccus wraps the config's own ValueError: report the root cause
        while err.__cause__ is not None:
            err = err.__cause__
        print(f"repadapt-experiment: error: {err}", file=sys.stderr)
        return 2
    import datasets

    from eval.protocol.runner import run_experiment

    datasets.disable_progress_bars()
    logging.getLogger("lerobot").setLevel(logging.ERROR)
    try:
        results = run_experiment(cfg)
    except (RuntimeError, ValueError, FileNotFoundError, FileExistsError) as err:
        print(f"repadapt-experiment: error: {err}", file=sys.stderr)
        return 1
    print(
        f"repadapt-experiment: {cfg.pair_name} done in {results['this_run']['wall_s']:.0f} s; "
        f"report: {cfg.output_dir}/report.md"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
