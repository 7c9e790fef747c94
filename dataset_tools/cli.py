"""``repadapt-data``: record, inspect, merge and share expert demonstrations.

    repadapt-data record --task=door --num_episodes=30 --repo_id=local/door --root=DIR --seed=0
    repadapt-data info   --repo_id=local/door --root=DIR
    repadapt-data merge  --repo_ids="['local/a','local/b']" --roots="['A','B']" --repo_id=local/ab --root=DIR
    repadapt-data push   --repo_id=user/name --root=DIR [--remote=URL]
    repadapt-data pull   --repo_id=user/name --root=DIR [--revision=REV] [--remote=URL]

Flags follow LeRobot's style (``--key=value``), parsed by draccus from the dataclasses below.
"""

from __future__ import annotations

import logging
import sys
from dataclasses import dataclass, field

import draccus

from policies.repadapt.cli_errors import USER_ERRORS, parse_flags, run_cli


@dataclass
class RecordConfig:
    """Record expert demonstrations of a registry task as a LeRobot dataset.

    Args:
        task: registry name (pendulum, cartpole, window-open, window-close, door, hammer) or a
            Meta-World v3 environment name with a scripted policy.
        num_episodes: episodes to keep.
        repo_id: the dataset's repository id (``user/name``; ``local/name`` for local use).
        root: directory to write the dataset to; must not exist unless ``overwrite``.
        seed: seed of the first episode; episode k uses seed + k (failed ones are skipped).
        expert_path: DAPG expert file (.pickle or .npz) or its directory; default $REPADAPT_EXPERT_DIR.
        expert_noise: Gaussian action noise of the expert (fraction of the action range; for DAPG,
            a multiple of the policy's own exp(log_std)).
        keep_failures: keep failed episodes too.
        render: add the camera as ``observation.images.<camera>`` video (off-screen, MUJOCO_GL=egl).
        overwrite: replace an existing ``root``.
    """

    task: str = "pendulum"
    num_episodes: int = 30
    repo_id: str = "local/pendulum"
    root: str = "data/pendulum"
    seed: int = 0
    expert_path: str | None = None
    expert_noise: float = 0.0
    keep_failures: bool = False
    render: bool = False
    overwrite: bool = False


@dataclass
class InfoConfig:
    """Print episodes, frames, tasks, sizes and per-task return and success of a dataset."""

    repo_id: str = "local/pendulum"
    root: str = "data/pendulum"


@dataclass
class MergeConfig:
    """Merge datasets of different tasks (any sizes) into one, each frame keeping its task."""

    repo_ids: list[str] = field(default_factory=list)
    roots: list[str] = field(default_factory=list)
    repo_id: str = "local/merged"
    root: str = "data/merged"
    overwrite: bool = False


@dataclass
class PushConfig:
    """Publish a dataset to the Hub (LeRobot's push_to_hub) or to a directory / fsspec remote."""

    repo_id: str = ""
    root: str = ""
    remote: str | None = None
    private: bool = False


@dataclass
class PullConfig:
    """Fetch a dataset from the Hub or from a directory / fsspec remote into ``root``."""

    repo_id: str = ""
    root: str = ""
    remote: str | None = None
    revision: str | None = None
    overwrite: bool = False


def run_record(cfg: RecordConfig) -> None:
    from dataset_tools.record import record_dataset

    s = record_dataset(
        cfg.task,
        cfg.num_episodes,
        cfg.repo_id,
        cfg.root,
        seed=cfg.seed,
        expert_path=cfg.expert_path,
        expert_noise=cfg.expert_noise,
        keep_failures=cfg.keep_failures,
        render=cfg.render,
        overwrite=cfg.overwrite,
    )
    print(
        f"recorded {s.episodes} episodes ({s.frames} frames) of {cfg.task} to {s.root}; "
        f"expert success {s.successes}/{s.attempted} (seeds {s.seeds[0]}..{s.seeds[-1]})"
    )


def run_info(cfg: InfoConfig) -> None:
    from dataset_tools.info import dataset_summary, format_summary

    print(format_summary(dataset_summary(cfg.repo_id, cfg.root)))


def run_merge(cfg: MergeConfig) -> None:
    from dataset_tools.merge import merge_datasets

    root = merge_datasets(cfg.repo_ids, cfg.roots, cfg.repo_id, cfg.root, overwrite=cfg.overwrite)
    print(f"merged {len(cfg.repo_ids)} datasets into {root}")


def run_push(cfg: PushConfig) -> None:
    from dataset_tools.hub import push_dataset

    _require(cfg.repo_id, "--repo_id")
    _require(cfg.root, "--root")
    print(
        f"pushed {cfg.root} to {push_dataset(cfg.repo_id, cfg.root, remote=cfg.remote, private=cfg.private)}"
    )


def run_pull(cfg: PullConfig) -> None:
    from dataset_tools.hub import pull_dataset

    _require(cfg.repo_id, "--repo_id")
    _require(cfg.root, "--root")
    root = pull_dataset(
        cfg.repo_id, cfg.root, remote=cfg.remote, revision=cfg.revision, overwrite=cfg.overwrite
    )
    print(f"pulled {cfg.repo_id} into {root}")


def _require(value: str, flag: str) -> None:
    if not value:
        raise ValueError(f"{flag} is required")


COMMANDS = {
    "record": (RecordConfig, run_record),
    "info": (InfoConfig, run_info),
    "merge": (MergeConfig, run_merge),
    "push": (PushConfig, run_push),
    "pull": (PullConfig, run_pull),
}


def main(argv: list[str] | None = None) -> int:
    """Console entry point; 0, 1 for bad input or a failed command, 2 for a bad flag, 130 on Ctrl-C."""
    argv = sys.argv[1:] if argv is None else argv
    prog = "repadapt-data"
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in COMMANDS:
        if argv and argv[0] not in ("-h", "--help"):
            print(
                f"{prog}: error: unknown command {argv[0]!r}; choose from {', '.join(COMMANDS)}",
                file=sys.stderr,
            )
            return 2
        print(f"usage: {prog} {{{','.join(COMMANDS)}}} [--flag=value ...]\n" + (__doc__ or ""))
        return 0
    config_class, run = COMMANDS[argv[0]]

    def body() -> None:
        cfg = parse_flags(
            lambda: draccus.parse(config_class=config_class, args=argv[1:], prog=f"{prog} {argv[0]}")
        )
        _quiet_libraries()
        run(cfg)

    return run_cli(
        f"{prog} {argv[0]}",
        body,
        errors=(*USER_ERRORS, RuntimeError),
        interrupted="; nothing was written at the output path",
    )


def _quiet_libraries() -> None:
    import datasets

    datasets.disable_progress_bars()
    logging.getLogger("lerobot").setLevel(logging.ERROR)


if __name__ == "__main__":
    sys.exit(main())
