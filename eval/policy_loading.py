"""What evaluation acts with: a LeRobot checkpoint of any policy type, or the registry's expert.

``load_policy("expert:door")`` gives the task's expert; ``load_policy(DIR)`` loads a LeRobot
checkpoint as ``lerobot-eval`` does (config type -> policy class -> ``from_pretrained``, and the
checkpoint's own pre/post processors through ``make_pre_post_processors``). An in-memory
``PreTrainedPolicy`` or :class:`EvalPolicy` is accepted too. Every failure to load, or a policy
that does not fit the task, is an :class:`EvalInputError` naming the flag or path.

A repadapt policy on the CPU whose processors change nothing (its own pipelines: IDENTITY
normalisation, CPU device) acts through :class:`~policies.repadapt.inference.RepAdaptInference`,
a numpy copy of ``select_action`` (same actions to float32 rounding, several times faster at the
batch sizes of evaluation; ``benchmarks/RESULTS.md``, "Evaluation speed"). Every other policy goes
through its LeRobot processors and ``select_action``.
"""

from __future__ import annotations

import json
import logging
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any

import numpy as np

from dataset_tools.tasks import Task, get_task
from eval.errors import EvalInputError

logger = logging.getLogger(__name__)

EXPERT_PREFIX = "expert:"
STATE_KEY = "observation.state"
ENV_STATE_KEY = "observation.environment_state"
ACTION_KEY = "action"
PREPROCESSOR_FILE = "policy_preprocessor.json"


class EvalPolicy(ABC):
    """A policy as evaluation sees it: batched raw states in, raw actions out."""

    name: str = "policy"
    kind: str = "policy"
    path: str | None = None
    known_tasks: list[str] | None = None

    def reset(self) -> None:  # noqa: B027 (optional hook)
        """Called before every batch of episodes starts."""

    @abstractmethod
    def act(self, states: np.ndarray, task: str) -> np.ndarray:
        """(B, D) raw states of ``task`` -> (B, A) float32 actions."""

    def embed(self, states: np.ndarray, task: str) -> np.ndarray | None:
        """(B, D) states -> (B, Z) task embeddings, or None if the policy has none."""
        return None

    def demo_seeds(self, task: str) -> set[int]:
        """Env seeds of ``task`` that the policy's demonstrations were recorded with."""
        return set()

    def worker_actor(self, task: str) -> Any | None:
        """A picklable, torch-free, stateless stand-in for :meth:`act` on ``task``, or None.

        An object with ``act(states (k, D)) -> (k, A)`` giving the actions :meth:`act` gives (and
        optionally ``reset()``, called before every batch); vector envs then run whole episodes in
        their worker processes (:meth:`eval.env_groups.EnvGroup.run_episodes`). None (the
        default) keeps every action in this process, one batched :meth:`act` per step.
        """
        return None

    def check_task(self, task: Task) -> None:  # noqa: B027 (optional hook)
        """Raise :class:`EvalInputError` if the policy cannot act in ``task``."""

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "type": self.kind, "path": self.path, "known_tasks": self.known_tasks}


class ExpertPolicy(EvalPolicy):
    """The registry's deterministic expert of a task (``--policy.path=expert:<task>``)."""

    kind = "expert"

    def __init__(self, task_name: str):
        try:
            self.task = get_task(task_name)
        except ValueError as err:
            raise EvalInputError(f"--policy.path={EXPERT_PREFIX}{task_name}: {err}") from None
        self.name = f"{EXPERT_PREFIX}{self.task.name}"
        env = self.task.make_env()
        try:
            self.expert = self.task.make_expert(env)
        except FileNotFoundError as err:
            raise EvalInputError(f"--policy.path={self.name}: {err}") from None
        finally:
            env.close()

    def reset(self) -> None:
        self.expert.reset()

    def act(self, states: np.ndarray, task: str) -> np.ndarray:
        return self.expert.act(np.asarray(states).reshape(len(states), -1)).reshape(len(states), -1)

    def worker_actor(self, task: str):
        return self.expert  # an Expert is numpy only, picklable, and acts on (k, D) batches

    def check_task(self, task: Task) -> None:
        if (task.state_dim, task.action_dim) != (self.task.state_dim, self.task.action_dim):
            raise EvalInputError(
                f"--policy.path={self.name} acts on states of {self.task.state_dim} dims with "
                f"{self.task.action_dim} actions, but --task={task.name} has {task.state_dim} and "
                f"{task.action_dim}"
            )


class LeRobotPolicy(EvalPolicy):
    """A LeRobot ``PreTrainedPolicy`` with its pre/post processors.

    The batch holds ``observation.state`` (and ``observation.environment_state``, the same state,
    when the policy's input features ask for it) and ``task`` (the registry name), as
    ``lerobot-eval`` would give it with ``--env.type=repadapt``.
    """

    kind = "lerobot"

    def __init__(self, policy, preprocessor, postprocessor, path: str | None = None):
        import torch

        self.torch = torch
        self.policy = policy.eval()
        self.preprocessor = preprocessor
        self.postprocessor = postprocessor
        self.config = policy.config
        self.kind = str(getattr(self.config, "type", type(policy).__name__))
        self.path = path
        self.name = f"{self.kind}:{path}" if path else self.kind
        specs = getattr(self.config, "tasks", None)
        self.task_specs = {s.name: s for s in specs} if specs else None
        self.known_tasks = list(self.task_specs) if self.task_specs is not None else None
        self.wants_env_state = ENV_STATE_KEY in (self.config.input_features or {})
        try:
            self.device = next(policy.parameters()).device
        except StopIteration:
            self.device = torch.device("cpu")
        self.inference = numpy_inference(policy, preprocessor, postprocessor, self.device)

    def reset(self) -> None:
        self.policy.reset()

    def _flag(self) -> str:
        return f"--policy.path={self.path}" if self.path else f"the policy ({self.kind})"

    def check_task(self, task: Task) -> None:
        if self.task_specs is not None:
            spec = self.task_specs.get(task.name)
            if spec is None:
                raise EvalInputError(
                    f"{self._flag()} knows the tasks {self.known_tasks}, not --task={task.name}"
                )
            dims, own = (spec.state_dim, spec.action_dim), (task.state_dim, task.action_dim)
            if dims != own:
                raise EvalInputError(
                    f"{self._flag()} has task {task.name!r} with state/action dims {dims}, but the "
                    f"registry's --task={task.name} has {own}"
                )
            return
        features = {**(self.config.input_features or {}), **(self.config.output_features or {})}
        for key, want, what in (
            (STATE_KEY, task.state_dim, "state"),
            (ENV_STATE_KEY, task.state_dim, "state"),
            (ACTION_KEY, task.action_dim, "action"),
        ):
            feature = features.get(key)
            if feature is not None and tuple(feature.shape) != (want,):
                raise EvalInputError(
                    f"{self._flag()} expects {key} of shape {tuple(feature.shape)}, but --task={task.name} "
                    f"has a {what} of {want} dims"
                )
        if STATE_KEY not in features and ENV_STATE_KEY not in features:
            raise EvalInputError(
                f"{self._flag()} takes neither {STATE_KEY} nor {ENV_STATE_KEY} (inputs: "
                f"{list(self.config.input_features or {})}): it cannot act on --task={task.name}'s state"
            )

    def worker_actor(self, task: str):
        if self.inference is None or type(self).act is not LeRobotPolicy.act:
            return None  # a subclass that changes act (e.g. pads states) must act here
        from policies.repadapt.inference import TaskActor

        return TaskActor(self.inference, task)

    def act(self, states: np.ndarray, task: str) -> np.ndarray:
        n = len(states)
        if self.inference is not None:
            return self.inference.act(np.asarray(states).reshape(n, -1), task)
        torch = self.torch
        state = torch.tensor(np.asarray(states).reshape(n, -1), dtype=torch.float32)  # copied: queues keep it
        batch: dict[str, Any] = {STATE_KEY: state, "task": [task] * n}
        if self.wants_env_state:
            batch[ENV_STATE_KEY] = state
        batch = self.preprocessor(batch)
        with torch.inference_mode():
            action = self.policy.select_action(batch)
        action = self.postprocessor(action)
        return action.detach().to("cpu").numpy().astype(np.float32, copy=False).reshape(n, -1)

    def embed(self, states: np.ndarray, task: str) -> np.ndarray | None:
        embed = getattr(self.policy, "embed", None)
        if not callable(embed):
            return None
        if self.inference is not None:
            return self.inference.embed(np.asarray(states).reshape(len(states), -1), task)
        torch = self.torch
        state = torch.as_tensor(np.asarray(states, dtype=np.float32).reshape(len(states), -1))
        with torch.inference_mode():
            z = embed(state.to(self.device), [task] * len(states))
        return z.detach().to("cpu").numpy()

    def demo_seeds(self, task: str) -> set[int]:
        if self.task_specs is None or task not in self.task_specs:
            return set()
        return {int(s) for s in self.task_specs[task].seeds}


def _identity_processors(preprocessor, postprocessor) -> bool:
    """Whether both pipelines are LeRobot's defaults doing nothing to 2-D CPU float32 batches.

    Rename with an empty map, batch dim (a no-op on batched states), CPU device with no dtype
    change, and (un)normalisers whose every feature's mode is IDENTITY: what
    ``make_repadapt_pre_post_processors`` builds. Anything else (another step, real statistics
    in use, another device) needs LeRobot's own path.
    """
    from lerobot.configs.types import NormalizationMode

    def trivial(step) -> bool:
        name = type(step).__name__
        if name == "RenameObservationsProcessorStep":
            return not step.rename_map
        if name == "AddBatchDimensionProcessorStep":
            return True
        if name == "DeviceProcessorStep":
            return str(step.device) == "cpu" and step.float_dtype in (None, "float32")
        if name in ("NormalizerProcessorStep", "UnnormalizerProcessorStep"):
            modes = [step.norm_map.get(f.type, NormalizationMode.IDENTITY) for f in step.features.values()]
            return all(mode == NormalizationMode.IDENTITY for mode in modes)
        return False

    steps = [*getattr(preprocessor, "steps", [None]), *getattr(postprocessor, "steps", [None])]
    return all(step is not None and trivial(step) for step in steps)


def numpy_inference(policy, preprocessor, postprocessor, device):
    """The numpy copy of a repadapt policy's ``select_action`` when it is exact, else None.

    Only for a :class:`RepAdaptPolicy` itself (not a subclass) on the CPU with processors that
    change nothing (:func:`_identity_processors`).
    """
    from policies.repadapt.inference import RepAdaptInference, UnsupportedNetwork
    from policies.repadapt.modeling_repadapt import RepAdaptPolicy

    if type(policy) is not RepAdaptPolicy or str(device) != "cpu":
        return None
    if not _identity_processors(preprocessor, postprocessor):
        logger.info("repadapt policy with non-trivial processors: acting through LeRobot's select_action")
        return None
    try:
        return RepAdaptInference.from_policy(policy)
    except UnsupportedNetwork as err:
        logger.info(f"repadapt policy acts through select_action: {err}")
        return None


def resolve_checkpoint_dir(path: str | Path) -> Path:
    """The ``pretrained_model`` dir: ``path`` itself, or under ``checkpoints/last`` of a training run."""
    p = Path(path).expanduser()
    if not p.exists():
        raise EvalInputError(f"--policy.path={path} does not exist")
    if not p.is_dir():
        raise EvalInputError(
            f"--policy.path={path} is a file, not a LeRobot checkpoint directory "
            "(the pretrained_model directory with config.json and model.safetensors)"
        )
    for candidate in (p, p / "pretrained_model", p / "checkpoints" / "last" / "pretrained_model"):
        if (candidate / "config.json").is_file():
            return candidate
    raise EvalInputError(
        f"--policy.path={path} is not a LeRobot policy checkpoint: it has no config.json (pass a "
        "checkpoint's pretrained_model directory, e.g. OUTPUT/checkpoints/last/pretrained_model)"
    )


def _policy_type(directory: Path, flag: str) -> str:
    try:
        data = json.loads((directory / "config.json").read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise EvalInputError(f"{flag}: {directory / 'config.json'} is not valid JSON ({err})") from None
    policy_type = data.get("type") if isinstance(data, dict) else None
    if not isinstance(policy_type, str):
        raise EvalInputError(
            f"{flag}: {directory / 'config.json'} is not a LeRobot policy config (no 'type')"
        )
    return policy_type


def load_checkpoint(path: str | Path, device: str = "cpu") -> LeRobotPolicy:
    """Load a LeRobot checkpoint of any registered policy type, with its processors, on ``device``."""
    flag = f"--policy.path={path}"
    directory = resolve_checkpoint_dir(path)  # before the slow imports: a wrong path fails fast
    policy_type = _policy_type(directory, flag)

    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors
    from lerobot.utils.import_utils import register_third_party_plugins

    import policies.repadapt.configuration_repadapt  # noqa: F401  (the repadapt type, plugin or not)

    register_third_party_plugins()
    if policy_type not in PreTrainedConfig.get_known_choices():
        raise EvalInputError(
            f"{flag}: policy type {policy_type!r} is not a registered LeRobot policy "
            f"(known: {sorted(PreTrainedConfig.get_known_choices())})"
        )
    if not (directory / "model.safetensors").is_file():
        raise EvalInputError(f"{flag}: {directory} has no model.safetensors")
    if not (directory / PREPROCESSOR_FILE).is_file():
        raise EvalInputError(f"{flag}: {directory} has no {PREPROCESSOR_FILE} (LeRobot processors)")
    try:
        config = PreTrainedConfig.from_pretrained(directory)
        config.pretrained_path = directory
        config.device = device
        policy = get_policy_class(policy_type).from_pretrained(directory, config=config)
        policy.to(device)
        pre_overrides = {}
        if "device_processor" in (directory / PREPROCESSOR_FILE).read_text():
            pre_overrides["device_processor"] = {"device": device}
        preprocessor, postprocessor = make_pre_post_processors(
            policy_cfg=config, pretrained_path=str(directory), preprocessor_overrides=pre_overrides
        )
    except EvalInputError:
        raise
    except Exception as err:  # a corrupt or foreign checkpoint: report it, do not trace back
        raise EvalInputError(f"{flag}: could not load the LeRobot policy in {directory}: {err}") from err
    return LeRobotPolicy(policy, preprocessor, postprocessor, path=str(directory))


def wrap_pretrained(policy, processors: tuple | None = None) -> LeRobotPolicy:
    """An in-memory ``PreTrainedPolicy``: its processors from ``processors``, its checkpoint, or fresh."""
    from lerobot.policies.factory import make_pre_post_processors

    if processors is not None:
        pre, post = processors
    else:
        pretrained = getattr(policy.config, "pretrained_path", None)
        if pretrained and (Path(pretrained) / PREPROCESSOR_FILE).is_file():
            pre, post = make_pre_post_processors(policy.config, pretrained_path=str(pretrained))
        else:
            logger.warning("no processors given for the in-memory policy: using fresh ones (no statistics)")
            pre, post = make_pre_post_processors(policy.config)
    return LeRobotPolicy(policy, pre, post)


def load_policy(policy: Any, device: str = "cpu", processors: tuple | None = None) -> EvalPolicy:
    """``expert:<task>``, a checkpoint path, a ``PreTrainedPolicy`` or an :class:`EvalPolicy`."""
    if isinstance(policy, EvalPolicy):
        return policy
    if isinstance(policy, str | Path):
        text = str(policy)
        if not text:
            raise EvalInputError("--policy.path is required (a checkpoint directory or expert:<task>)")
        if text.startswith(EXPERT_PREFIX):
            return ExpertPolicy(text[len(EXPERT_PREFIX) :])
        return load_checkpoint(text, device)
    from lerobot.policies.pretrained import PreTrainedPolicy

    if isinstance(policy, PreTrainedPolicy):
        return wrap_pretrained(policy, processors)
    raise EvalInputError(f"cannot evaluate a {type(policy).__name__}: pass a checkpoint path or a policy")
