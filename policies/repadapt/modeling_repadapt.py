"""RepAdaptPolicy: the LeRobot-facing wrapper around E, G, D and the paper's algorithms.

The mathematics lives in :mod:`.networks` and :mod:`.algorithms`; this module turns LeRobot
batches (padded ``observation.state``, ``action``, per-sample ``task`` strings) into the
normalised, padded tensors they work on, picks Algorithm 1 or 2 per iteration, and implements
the LeRobot contract (``forward``, ``select_action``, save/load).

One network serves every task the policy knows: inputs and outputs are padded to the largest
state and action dimensions over those tasks, and each task's action is cut back to its own
size. The network never sees the task identity; the task string only selects the normalisation
statistics (each task's own, from its ``TaskSpec`` in the config, so that training from a
checkpoint on a new dataset cannot change how the known tasks are seen).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.policies.utils import log_model_loading_keys
from lerobot.utils.constants import ACTION, OBS_STATE
from lerobot.utils.device_utils import resolve_safetensors_device
from safetensors.torch import load_file
from torch import Tensor, nn
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

from .algorithms import (
    LossWeights,
    StepBatch,
    algorithm1_step,
    algorithm2_branch,
    algorithm2_review_step,
    algorithm2_target_step,
    review_probability,
)
from .configuration_repadapt import RepAdaptConfig
from .dataset_checks import check_dataset, check_task_specs_fit
from .networks import RepAdaptNetworks, pad_state_dict_to
from .task_spec import TaskSpec, read_task_specs

logger = logging.getLogger(__name__)

MIN_STD = 1e-6  # a statistic below this is a constant feature: it is centred, not scaled
AVERAGED_PREFIX = "averaged."  # state-dict keys of the weight average (``ema_decay`` > 0)
AVERAGED_MODULE_PREFIX = AVERAGED_PREFIX + "module."  # its E and G, as "averaged.module.encoder..."


def acting_part(model: RepAdaptNetworks) -> nn.ModuleDict:
    """E and G of ``model`` (the networks that act; D only trains), sharing its parameters."""
    return nn.ModuleDict({"encoder": model.encoder, "generator": model.generator})


def add_dataset_tasks(
    config: RepAdaptConfig, specs: dict[str, TaskSpec], dataset_tasks: Sequence[str]
) -> list[str]:
    """Add the dataset's tasks that ``config`` does not know yet; return their names.

    ``dataset_tasks`` are the per-frame task strings of the dataset (its ``meta/tasks``), each of
    which must have a spec in ``meta/repadapt_tasks.json``. When the config already knew some
    tasks, the new ones become ``config.target_tasks`` (replacing earlier targets, which are now
    known and reviewed): this is how adaptation is detected. A dataset with no new task (e.g. on
    ``--resume``) leaves ``target_tasks`` unchanged. Known tasks keep the config's spec, so the
    source statistics survive adaptation.
    """
    missing = [t for t in dataset_tasks if t not in specs]
    if missing:
        raise ValueError(
            f"dataset tasks {missing} have no entry in meta/repadapt_tasks.json (it lists {list(specs)})"
        )
    known = {t.name: t for t in config.tasks}
    new: list[str] = []
    for name in dataset_tasks:
        spec = specs[name]
        if name in known:
            old = known[name]
            if (old.state_dim, old.action_dim) != (spec.state_dim, spec.action_dim):
                raise ValueError(
                    f"task {name!r} has state/action dims ({spec.state_dim}, {spec.action_dim}) "
                    f"in the dataset but ({old.state_dim}, {old.action_dim}) in the policy"
                )
        elif name not in new:
            new.append(name)
    if new:
        had_tasks = bool(config.tasks)
        config.tasks = [*config.tasks, *(specs[n] for n in new)]
        if had_tasks:
            config.target_tasks = list(new)
            logger.info(f"repadapt: adapting to target tasks {new}; reviewing {config.source_tasks}")
    return new


def _as_2d(x: Tensor) -> Tensor:
    """Features of shape (1,) arrive as (B,): make them (B, 1)."""
    return x[:, None] if x.dim() == 1 else x


def _action_2d(action: Tensor, batch_size: int) -> Tensor:
    """(B, A) actions from what LeRobot hands over.

    A (1,)-shaped action comes out of the DataLoader as (B,), and LeRobot's batch-dim processor
    step then makes it (1, B); both are (B, 1) here.
    """
    return action.reshape(batch_size, -1)


def _fit_width(x: Tensor, width: int) -> Tensor:
    """Zero pad or cut the last dimension of ``x`` to ``width``."""
    if x.shape[-1] >= width:
        return x[..., :width]
    return torch.nn.functional.pad(x, (0, width - x.shape[-1]))


class RepAdaptPolicy(PreTrainedPolicy):
    """Repetition-based task adaptation agent (Sensors 2022, sections 4.1-4.2)."""

    config_class = RepAdaptConfig
    name = "repadapt"

    def __init__(
        self,
        config: RepAdaptConfig,
        dataset_stats: dict[str, dict[str, Tensor]] | None = None,
        dataset_meta: Any | None = None,
        **kwargs: Any,
    ):
        """Build the networks for every task in ``config.tasks`` plus the dataset's new ones.

        Args:
            config: The policy configuration.
            dataset_stats: LeRobot's dataset statistics; unused (each task's own statistics come
                from ``meta/repadapt_tasks.json``), accepted because ``make_policy`` passes them.
            dataset_meta: The training dataset's metadata; its ``meta/repadapt_tasks.json`` adds
                the tasks the config does not know yet (they become the adaptation targets when
                the config knew some already).
        """
        super().__init__(config)
        del dataset_stats
        if dataset_meta is not None:
            check_dataset(dataset_meta.root)  # done already (and not redone) under repadapt-train
            specs = read_task_specs(dataset_meta.root)
            tasks = dataset_meta.tasks
            names = list(tasks.index) if tasks is not None else list(specs)
            check_task_specs_fit(dataset_meta.root, specs, dataset_meta.features, names)
            add_dataset_tasks(config, specs, names)
            if OBS_STATE in dataset_meta.features:
                shape = tuple(dataset_meta.features[OBS_STATE]["shape"])
                config.input_features = {
                    **(config.input_features or {}),
                    OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=shape),
                }
        config.validate_features()
        self.config = config
        self.model = RepAdaptNetworks(
            state_dim=config.max_state_dim,
            action_dim=config.max_action_dim,
            embedding_dim=config.embedding_dim,
            hidden_dim=config.hidden_dim,
            num_hidden_layers=config.num_hidden_layers,
            discriminator_uses_state=config.discriminator_input == "state_action",
        )
        self.averaged: AveragedModel | None = None
        if config.ema_decay > 0:
            self.averaged = AveragedModel(
                acting_part(self.model), multi_avg_fn=get_ema_multi_avg_fn(config.ema_decay)
            )
            self.averaged.requires_grad_(False)
        self._register_task_tables()

    # --- per-task tables ---------------------------------------------------------------------

    def _register_task_tables(self) -> None:
        """Per-task statistics and masks as non-persistent buffers (rebuilt from the config)."""
        cfg = self.config
        n_tasks, s_dim, a_dim = len(cfg.tasks), cfg.max_state_dim, cfg.max_action_dim
        tables = {
            "state_mean": torch.zeros(n_tasks, s_dim),
            "state_std": torch.ones(n_tasks, s_dim),
            "state_mask": torch.zeros(n_tasks, s_dim),
            "action_mean": torch.zeros(n_tasks, a_dim),
            "action_std": torch.ones(n_tasks, a_dim),
            "action_mask": torch.zeros(n_tasks, a_dim),
        }
        for i, t in enumerate(cfg.tasks):
            tables["state_mean"][i, : t.state_dim] = torch.tensor(t.state_mean)
            tables["state_std"][i, : t.state_dim] = torch.tensor(t.state_std)
            tables["state_mask"][i, : t.state_dim] = 1.0
            tables["action_mean"][i, : t.action_dim] = torch.tensor(t.action_mean)
            tables["action_std"][i, : t.action_dim] = torch.tensor(t.action_std)
            tables["action_mask"][i, : t.action_dim] = 1.0
        for key in ("state_std", "action_std"):
            std = tables[key]
            tables[key] = torch.where(std < MIN_STD, torch.ones_like(std), std)
        tables["state_std"] = tables["state_std"].clamp(min=cfg.state_std_floor)
        if cfg.state_normalization == "first_task" and n_tasks > 1:
            first = cfg.tasks[0].state_dim  # every task by the first task's statistics where it has them
            tables["state_mean"][1:, :first] = tables["state_mean"][0, :first]
            tables["state_std"][1:, :first] = tables["state_std"][0, :first]
        tables["is_source"] = torch.tensor([t.name not in cfg.target_tasks for t in cfg.tasks])
        tables["state_dims"] = torch.tensor([t.state_dim for t in cfg.tasks])
        tables["action_dims"] = torch.tensor([t.action_dim for t in cfg.tasks])
        for key, value in tables.items():
            self.register_buffer(key, value, persistent=False)
        self._task_index = {t.name: i for i, t in enumerate(cfg.tasks)}

    def task_ids(self, tasks: str | Sequence[str] | None, batch_size: int, state_width: int) -> Tensor:
        """Index of each sample's task in ``config.tasks``.

        With no task strings: the only known task, or the only task whose state dimension equals
        the batch's state width; otherwise an error.
        """
        if tasks is None:
            if len(self.config.tasks) == 1:
                index = 0
            else:
                matches = [i for i, t in enumerate(self.config.tasks) if t.state_dim == state_width]
                if len(matches) != 1:
                    raise ValueError(
                        f"the batch has no `task` strings and its state width {state_width} "
                        f"does not identify one of the policy's tasks {self.config.task_names} (state dims "
                        f"{[t.state_dim for t in self.config.tasks]}): pass batch['task']"
                    )
                index = matches[0]
            return torch.full((batch_size,), index, dtype=torch.long, device=self.state_mean.device)
        if isinstance(tasks, str):
            tasks = [tasks] * batch_size
        if len(tasks) != batch_size:
            raise ValueError(f"the batch has {len(tasks)} task strings for {batch_size} samples")
        try:
            ids = [self._task_index[t] for t in tasks]
        except KeyError as err:
            raise ValueError(
                f"task {err.args[0]!r} in the batch is not one this policy knows: {self.config.task_names}"
            ) from None
        return torch.tensor(ids, dtype=torch.long, device=self.state_mean.device)

    def normalize_state(self, state: Tensor, ids: Tensor) -> tuple[Tensor, Tensor]:
        """Raw (B, >=S_task) states -> normalised states padded to the policy's width, and masks."""
        state = _as_2d(state).float()
        need = int(self.state_dims[ids].max())
        if state.shape[-1] < need:
            raise ValueError(f"the batch's states have {state.shape[-1]} dims, its tasks need {need}")
        mask = self.state_mask[ids]
        state = _fit_width(state, self.config.max_state_dim)
        clip = self.config.state_clip
        return ((state - self.state_mean[ids]) / self.state_std[ids]).clamp(-clip, clip) * mask, mask

    def normalize_action(self, action: Tensor, ids: Tensor) -> tuple[Tensor, Tensor]:
        """Raw (B, >=A_task) expert actions -> normalised actions padded to the policy's width, and masks."""
        action = _as_2d(action).float()
        need = int(self.action_dims[ids].max())
        if action.shape[-1] < need:
            raise ValueError(f"the batch's actions have {action.shape[-1]} dims, its tasks need {need}")
        mask = self.action_mask[ids]
        action = _fit_width(action, self.config.max_action_dim)
        return (action - self.action_mean[ids]) / self.action_std[ids] * mask, mask

    def unnormalize_action(self, action: Tensor, ids: Tensor) -> Tensor:
        """Normalised padded actions -> raw actions, cut to the largest own action dim in the batch.

        A batch of one task gets (B, A_task); in a mixed batch a task with fewer action dims has
        zeros beyond its own.
        """
        raw = (action * self.action_std[ids] + self.action_mean[ids]) * self.action_mask[ids]
        return raw[:, : int(self.action_dims[ids].max())]

    def _step_batch(self, batch: dict[str, Any]) -> StepBatch:
        """A LeRobot batch as the objectives see it: normalised, padded, with masks and task ids.

        Row by row, so ``repadapt-train`` runs it once on all frames and indexes the result per
        step (the same values as normalising each batch).
        """
        state = _as_2d(batch[OBS_STATE])
        ids = self.task_ids(batch.get("task"), state.shape[0], state.shape[-1])
        state, state_mask = self.normalize_state(state, ids)
        action, action_mask = self.normalize_action(_action_2d(batch[ACTION], state.shape[0]), ids)
        return StepBatch(state, action, state_mask, action_mask, ids)

    # --- LeRobot contract ----------------------------------------------------------------------

    def get_optim_params(self) -> dict:
        return self.model.parameters()

    def acting_networks(self) -> tuple[nn.Module, nn.Module]:
        """(E, G) that act: the weight average when ``ema_decay`` > 0, else the trained ones."""
        if self.averaged is None:
            return self.model.encoder, self.model.generator
        return self.averaged.module["encoder"], self.averaged.module["generator"]

    @torch.no_grad()
    def update(self) -> None:
        """After each optimizer step (LeRobot's hook): fold the new E and G into the average."""
        if self.averaged is not None:
            self.averaged.update_parameters(acting_part(self.model))

    def reset(self) -> None:
        """Nothing to clear: the policy acts on the current state only."""

    def forward(self, batch: dict[str, Any] | StepBatch) -> tuple[Tensor, dict[str, float]]:
        """One training iteration: Algorithm 1 (no target tasks) or Algorithm 2 (adaptation).

        ``batch`` is LeRobot's batch, or one already normalised by :meth:`_step_batch`. In
        adaptation each call draws the branch (review with probability ``review_prob``) from
        the global torch RNG. Logs loss_E, loss_G, loss_D, loss_bc, d_accuracy, and in
        adaptation branch (1 review, 0 target).
        """
        cfg = self.config
        step_batch = batch if isinstance(batch, StepBatch) else self._step_batch(batch)
        logs: dict[str, float] = {}
        weights = LossWeights(cfg.contrastive_weight, cfg.adversarial_weight, cfg.bc_weight)
        if not cfg.target_tasks:
            losses = algorithm1_step(self.model, step_batch, cfg.source_noise_std, cfg.bc_weight, weights)
        else:
            p = review_probability(
                cfg.review_prob, len(cfg.source_tasks), len(cfg.target_tasks), cfg.review_schedule
            )
            review = algorithm2_branch(p)
            step = algorithm2_review_step if review else algorithm2_target_step
            losses = step(
                self.model,
                step_batch,
                self.is_source[step_batch.task_ids],
                cfg.source_noise_std,
                cfg.bc_weight,
                cfg.adapt_positive_pairs,
                weights,
            )
            logs["branch"] = float(review)
        logs.update(
            loss_E=losses.contrastive.item(),
            loss_G=losses.generator.item(),
            loss_D=losses.discriminator.item(),
            loss_bc=losses.bc.item(),
            d_accuracy=losses.d_accuracy.item(),
        )
        return losses.total, logs

    @torch.no_grad()
    def select_action(self, batch: dict[str, Any], **kwargs: Any) -> Tensor:
        """(B, A_task) unnormalised actions a = G(E(s)) for the batch's task."""
        state = _as_2d(batch[OBS_STATE])
        ids = self.task_ids(batch.get("task"), state.shape[0], state.shape[-1])
        norm_state, _ = self.normalize_state(state, ids)
        encoder, generator = self.acting_networks()
        return self.unnormalize_action(generator(encoder(norm_state)), ids)

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Any], **kwargs: Any) -> Tensor:
        """Like :meth:`select_action` with a chunk dimension of 1: (B, 1, A_task)."""
        return self.select_action(batch)[:, None]

    @torch.no_grad()
    def embed(self, states: Tensor, tasks: str | Sequence[str] | None = None) -> Tensor:
        """Task embeddings z = E(s) (B, embedding_dim) of raw states, normalised by their tasks."""
        states = _as_2d(states).to(self.state_mean.device)
        ids = self.task_ids(tasks, states.shape[0], states.shape[-1])
        norm_state, _ = self.normalize_state(states, ids)
        return self.acting_networks()[0](norm_state)

    # --- loading ---------------------------------------------------------------------------------

    @classmethod
    def _load_as_safetensor(
        cls, model: RepAdaptPolicy, model_file: str, map_location: str, strict: bool
    ) -> RepAdaptPolicy:
        """Load weights, zero padding them into larger layers when the policy has grown.

        A checkpoint that knew smaller tasks has narrower first layers of E and D and a narrower
        last layer of G: new input columns and new output rows are zero, so the grown policy
        returns exactly the checkpoint's actions on the checkpoint's tasks.
        """
        state = load_file(model_file, device=str(resolve_safetensors_device(map_location)))
        state = _fit_weight_average(model, state)
        state = pad_state_dict_to(model.state_dict(), state)
        missing, unexpected = model.load_state_dict(state, strict=strict)
        log_model_loading_keys(missing, unexpected)
        return model


def _fit_weight_average(model: RepAdaptPolicy, state: dict[str, Tensor]) -> dict[str, Tensor]:
    """Make a checkpoint's weight average fit ``model``'s ``ema_decay`` setting.

    A checkpoint without an average, loaded with ``ema_decay`` > 0, starts the average from its
    trained E and G (as a fresh policy does). A checkpoint with an average, loaded with
    ``ema_decay`` = 0, continues from the averaged E and G, the weights its evaluation used.
    """
    averaged = {k: v for k, v in state.items() if k.startswith(AVERAGED_PREFIX)}
    state = {k: v for k, v in state.items() if k not in averaged}
    if model.averaged is None:
        if averaged:
            logger.info("repadapt: ema_decay=0, continuing from the checkpoint's averaged E and G")
            prefix = AVERAGED_MODULE_PREFIX
            state.update(
                {"model." + k[len(prefix) :]: v for k, v in averaged.items() if k.startswith(prefix)}
            )
        return state
    if not averaged:
        averaged = {
            AVERAGED_MODULE_PREFIX + k[len("model.") :]: v
            for k, v in state.items()
            if k.startswith(("model.encoder.", "model.generator."))
        }
        averaged[AVERAGED_PREFIX + "n_averaged"] = torch.tensor(1, dtype=torch.long)
    return {**state, **averaged}
