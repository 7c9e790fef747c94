"""``repadapt-experiment``: one command for the paper's protocol on a task pair.

    repadapt-experiment --pair=pendulum-cartpole --output_dir=DIR [--seeds="[0,1,2]"] [--review_prob=0.1]

Running the same command again resumes: finished stages are not redone.
"""

from __future__ import annotations

import logging
import sys

import draccus

from eval.protocol.config import ExperimentConfig
from policies.repadapt.cli_errors import parse_flags, run_cli


def main(argv: list[str] | None = None) -> int:
    """Console entry point; 0, 2 for a bad flag, 1 for a failed run, 130 on Ctrl-C."""
    argv = sys.argv[1:] if argv is None else argv

    def body() -> None:
        cfg = parse_flags(
            lambda: draccus.parse(config_class=ExperimentConfig, args=argv, prog="repadapt-experiment")
        )
        import datasets

        from eval.protocol.runner import run_experiment

        datasets.disable_progress_bars()
        logging.getLogger("lerobot").setLevel(logging.ERROR)
        results = run_experiment(cfg)
        print(
            f"repadapt-experiment: {cfg.pair_name} done in {results['this_run']['wall_s']:.0f} s; "
            f"report: {cfg.output_dir}/report.md"
        )

    return run_cli(
        "repadapt-experiment",
        body,
        errors=(RuntimeError, ValueError, OSError),
        interrupted="; run the same command again to resume",
    )


if __name__ == "__main__":
    sys.exit(main())
