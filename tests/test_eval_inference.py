"""Evaluation's fast paths: repadapt's numpy inference against LeRobot's select_action, and
policies acting inside the vector env's workers against acting in the main process."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from policy_fixtures import make_merged_dataset
from test_eval_support import save_repadapt_checkpoint

from dataset_tools.tasks import get_task
from eval.evaluate import evaluate
from eval.policy_loading import EvalPolicy, LeRobotPolicy, load_policy
from eval.recorded_rollout import expert_states

pytestmark = pytest.mark.usefixtures("one_torch_thread")

# float32 rounding of sums in another order (OpenBLAS against torch), amplified by the layers;
# seen: <= 3e-7 of the action scale.
ROUNDING = {"rtol": 1e-5, "atol": 1e-5}


def lerobot_path(policy: LeRobotPolicy) -> LeRobotPolicy:
    """The same policy acting through its processors and select_action."""
    slow = LeRobotPolicy(policy.policy, policy.preprocessor, policy.postprocessor, path=policy.path)
    slow.inference = None
    return slow


def perturbed(checkpoint, seed: int = 0) -> LeRobotPolicy:
    """The checkpoint's policy with larger random weights than at initialisation (non-trivial
    actions, every layer mattering)."""
    policy = load_policy(str(checkpoint))
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in policy.policy.model.parameters():
            p.add_(0.2 * torch.randn(p.shape, generator=gen))
    return LeRobotPolicy(policy.policy, policy.preprocessor, policy.postprocessor, path=policy.path)


def assert_same_actions(fast: LeRobotPolicy, states: np.ndarray, task: str) -> None:
    policy = fast.policy  # the elementwise normalisation rounds exactly as torch's
    ids = policy.task_ids(task, len(states), states.shape[-1])
    with torch.no_grad():
        want, _ = policy.normalize_state(torch.as_tensor(states, dtype=torch.float32), ids)
    np.testing.assert_array_equal(fast.inference.normalize_state(states, task), want.numpy())
    slow = lerobot_path(fast)
    scale = np.abs(slow.act(states, task)).max() + 1.0
    for batch in (states[:1], states[:8], states):
        got, want = fast.act(batch, task), slow.act(batch, task)
        assert got.dtype == np.float32 and got.shape == want.shape
        np.testing.assert_allclose(got, want, rtol=ROUNDING["rtol"], atol=ROUNDING["atol"] * scale)
    z_fast, z_slow = fast.embed(states, task), slow.embed(states, task)
    z_scale = np.abs(z_slow).max() + 1.0
    np.testing.assert_allclose(z_fast, z_slow, rtol=ROUNDING["rtol"], atol=ROUNDING["atol"] * z_scale)


@pytest.mark.parametrize("task", ["pendulum", "door"])
def test_numpy_inference_acts_as_select_action_on_real_states(recorded, tmp_path, task):
    checkpoint = save_repadapt_checkpoint(recorded(task, 1), tmp_path / "pretrained_model", f"local/{task}")
    policy = perturbed(checkpoint)
    assert policy.inference is not None  # a repadapt checkpoint with its own processors: the fast path
    states = np.concatenate([expert_states(get_task(task), seed) for seed in (1000, 1001)])
    assert_same_actions(policy, states, task)


def test_numpy_inference_pads_and_normalises_each_task_as_the_policy(tmp_path):
    """Two tasks of different state sizes (first-task normalisation), states wider than a task's own."""
    from lerobot.datasets import LeRobotDatasetMetadata
    from lerobot.policies import make_policy, make_pre_post_processors

    from policies.repadapt.configuration_repadapt import RepAdaptConfig

    root, specs = make_merged_dataset(tmp_path / "merged")
    meta = LeRobotDatasetMetadata("local/merged", root=root)
    torch.manual_seed(0)
    config = RepAdaptConfig(device="cpu", push_to_hub=False, hidden_dim=32)
    policy = make_policy(config, ds_meta=meta)
    with torch.no_grad():
        policy.state_mean[1] += 0.3  # statistics that differ per task
    pre, post = make_pre_post_processors(config, dataset_stats=meta.stats)
    fast = LeRobotPolicy(policy, pre, post)
    assert fast.inference is not None
    rng = np.random.default_rng(0)
    for name, spec in specs.items():
        states = (rng.normal(size=(32, 4)) * 2).astype(np.float32)  # padded to the widest task
        assert_same_actions(fast, states, name)
        assert fast.act(states, name).shape == (32, spec.action_dim)


def test_processors_that_change_the_batch_keep_lerobots_path(recorded, tmp_path):
    from lerobot.configs.types import FeatureType, NormalizationMode

    checkpoint = save_repadapt_checkpoint(recorded("pendulum", 1), tmp_path / "pretrained_model")
    policy = load_policy(str(checkpoint))
    normalizer = next(s for s in policy.preprocessor.steps if type(s).__name__ == "NormalizerProcessorStep")
    normalizer.norm_map = {**normalizer.norm_map, FeatureType.STATE: NormalizationMode.MEAN_STD}
    rebuilt = LeRobotPolicy(policy.policy, policy.preprocessor, policy.postprocessor)
    assert rebuilt.inference is None and rebuilt.worker_actor("pendulum") is None


class MainProcessOnly(EvalPolicy):
    """A policy that cannot act in workers: every step's actions come from this process."""

    def __init__(self, inner: EvalPolicy):
        self.inner = inner

    def act(self, states, task):
        return self.inner.act(states, task)


@pytest.mark.parametrize("spec", ["expert:pendulum", "checkpoint"])
def test_acting_in_the_workers_gives_the_episodes_of_acting_in_the_main_process(recorded, tmp_path, spec):
    if spec == "checkpoint":
        spec = str(save_repadapt_checkpoint(recorded("pendulum", 1), tmp_path / "pretrained_model"))
    policy = load_policy(spec)
    assert policy.worker_actor("pendulum") is not None
    kwargs = {"num_episodes": 5, "seed": 3, "batch_size": 5, "workers": 2, "progress": False}
    in_workers = evaluate(policy, "pendulum", **kwargs)
    in_main = evaluate(MainProcessOnly(policy), "pendulum", **kwargs)
    assert in_workers["workers"] == 2
    if spec.startswith("expert:"):
        assert in_workers["episodes"] == in_main["episodes"]
        return
    # The network sees 3 rows a step in each worker, 6 in the main process: BLAS may sum them in
    # another order, so the returns agree to rounding.
    for ours, theirs in zip(in_workers["episodes"], in_main["episodes"], strict=True):
        assert {**ours, "return": 0} == {**theirs, "return": 0}
        assert ours["return"] == pytest.approx(theirs["return"], rel=1e-6)
