"""Pre- and post-processing pipelines of the repadapt policy."""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from .configuration_repadapt import RepAdaptConfig


def make_repadapt_pre_post_processors(
    config: RepAdaptConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """LeRobot's default pipelines: rename -> batch dim -> device -> normalise, and unnormalise -> cpu.

    The (un)normaliser steps are kept, so that ``lerobot-train --policy.path`` finds the steps it
    overrides, but ``config.normalization_mapping`` is IDENTITY for STATE and ACTION: the policy
    normalises each sample with its own task's statistics from ``config.tasks``, which the new
    dataset's statistics that ``lerobot-train`` injects into these steps cannot change.
    """
    return make_default_pre_post_processors(config, dataset_stats, normalizer_device=config.device)
