"""Configuration of the repetition-based task adaptation policy (Sensors 2022)."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.configs.types import FeatureType
from lerobot.optim import AdamConfig
from lerobot.optim.schedulers import CosineDecayWithWarmupSchedulerConfig
from lerobot.utils.constants import ACTION, OBS_STATE

from .task_spec import TaskSpec

DISCRIMINATOR_INPUTS = ("action", "state_action")
STATE_NORMALIZATIONS = ("per_task", "first_task")
REVIEW_SCHEDULES = ("shared", "per_task")
LR_SCHEDULES = ("constant", "cosine")


@PreTrainedConfig.register_subclass("repadapt")
@dataclass
class RepAdaptConfig(PreTrainedConfig):
    """Configuration class for the repadapt policy (task embedding E, generator G, discriminator D).

    The policy learns a source task (Algorithm 1) from a dataset with one task, or several tasks
    jointly (a baseline) from a dataset with several. Started from a checkpoint
    (``--policy.path``) on a dataset that adds tasks, it adapts (Algorithm 2): the tasks the
    checkpoint knew are reviewed with probability ``review_prob``, the new ones are the target.

    The fields you most likely change: ``review_prob``, ``bc_weight``, ``discriminator_input``,
    ``optimizer_lr``. ``tasks`` and ``target_tasks`` are filled in from the dataset's
    ``meta/repadapt_tasks.json`` and carried in config.json; you do not set them by hand.

    Inputs and outputs: ``observation.state`` (a state padded to the dataset's largest state
    dimension) is required as input, ``action`` as output; every batch carries ``task`` strings
    (task names as in ``tasks``). Normalisation happens inside the policy with each task's own
    statistics, so ``normalization_mapping`` must stay IDENTITY for STATE and ACTION (LeRobot's
    normaliser statistics are replaced by the new dataset's when training from a checkpoint,
    which would change how the source task is seen).

    Args:
        n_obs_steps: Number of observation steps fed to the policy; only 1 is supported.
        normalization_mapping: LeRobot's normalisation per feature type; IDENTITY for STATE and
            ACTION (required, see above).
        tasks: Every task the policy knows, as ``TaskSpec`` (dims, names, own statistics), in the
            order of its internal task index. Filled from the dataset.
        target_tasks: Names of the tasks being learned by adaptation (Algorithm 2's target); the
            other tasks are reviewed. Empty for source or joint training. Set when a checkpoint
            meets a dataset with new tasks; kept in config.json so ``--resume`` keeps it.
        embedding_dim: Dimension n of the task embedding z (paper 5.1.3: 64).
        hidden_dim: Width of every hidden layer of E, G and D (the paper gives no sizes).
        num_hidden_layers: Number of hidden layers of E, G and D.
        discriminator_input: What D scores: "action" (the paper, section 4.1.2) or
            "state_action" (a repair: an action-only D cannot tell which action belongs to
            which state, so it gives G no state-dependent signal; the probe measured 0% vs 17%
            success adversarial-only on Pendulum). Default "action", so that ``bc_weight=0``
            reproduces the paper.
        bc_weight: Weight of the behaviour-cloning term (masked MSE between G's and the
            expert's normalised actions), not in the paper. 0 reproduces the paper; default 1.0
            because adversarial-only training learned almost nothing offline in the probe.
        contrastive_weight: Weight of the contrastive loss L_E (paper: 1). 0 switches it off (an
            ablation; with ``adversarial_weight=0`` too, plain behaviour cloning with the same
            networks, the simplest rival).
        adversarial_weight: Weight of the adversarial loss L_GD (paper: 1). 0 switches it (and D's
            training) off.
        source_noise_std: Standard deviation of the Gaussian noise mu that makes the positive
            copy s + mu of each normalised state (paper: N(0, 1), so 1.0).
        review_prob: lambda of Algorithm 2, the probability that an adaptation iteration
            reviews the known tasks instead of learning the target (paper: 0.1). 0 is plain
            fine-tuning. Must lie in [0, 1].
        review_schedule: How lambda carries over to more than one known task (the paper has one
            source). "shared": every known task is reviewed together with probability lambda, so
            each of k known tasks gets about lambda / k of the iterations. "per_task": each known
            task weighs lambda against the target's 1 - lambda, so the review probability grows
            with k (``algorithms.review_probability``). Both are exactly lambda with one source
            and one target. Default "per_task", measured on ten Meta-World tasks in sequence
            (seeds 0 and 1): 100% average final success and -1.1 / 0.2 points forgetting, where
            "shared" kept 81% and forgot 21.1 points (benchmarks/RESULTS.md).
        state_normalization: How states are standardised before E. "per_task": each task by its
            own statistics (every task's states then look alike, centred at 0 with unit spread, and
            E has to tell them apart from small differences). "first_task": every task by the
            statistics of the first task the policy learned, on the dimensions it has (its own for
            the rest), so tasks keep their different ranges; the source is still seen exactly as
            before adaptation. Actions are always per task. Default "first_task", measured: on
            Pendulum -> CartPole (lambda 0.1, 9000 adaptation steps) it kept the source at 100%
            where "per_task" lost all of it (benchmarks/RESULTS.md, review sweep).
        state_std_floor: The smallest standard deviation a state feature is divided by (in the
            state's own units). A feature that barely moves in the demonstrations (Meta-World's
            window height, std ~3e-6) would otherwise turn a small offset in a later task (4 cm in
            WindowClose) into 10^4 standard deviations. Below 1e-6 a feature is only centred.
        state_clip: Normalised states are clipped to [-state_clip, state_clip] (SB3's
            VecNormalize default, 10), so a state far outside the data cannot swamp E.
        adapt_positive_pairs: Keep the noise-copy positive pairs of Algorithm 1 in L_E during
            adaptation (a departure: the paper's Algorithm 2 has negative pairs only, under
            which the embedding can only repel).
        optimizer_lr: Learning rate of the single Adam optimizer (paper 5.1.3: 1e-4).
        lr_schedule: "constant" (the paper gives one rate, no schedule) or "cosine": the rate decays
            from ``optimizer_lr`` to ``optimizer_lr * lr_final_ratio`` over each run's ``--steps``
            (LeRobot's ``CosineDecayWithWarmupSchedulerConfig``, no warm-up), so a run ends on
            small steps instead of wherever the adversarial game has swung to.
        lr_final_ratio: The cosine schedule's last rate as a fraction of ``optimizer_lr``.
        ema_decay: Act with an exponential moving average of E's and G's weights (decay per
            optimizer step; 0 switches it off and the policy acts with the trained weights).
            Not in the paper: a min-max game need not settle, and the weights at the last step
            are wherever it has swung to (Door -> Hammer's adaptation curve went 80 -> 100 ->
            20 -> 70% on one seed); averaging the iterates is the standard repair for GANs
            (Yazici et al., ICLR 2019). Training still updates and uses the trained weights;
            only acting (``select_action``, ``embed``, the checkpoints' evaluation) reads the
            average, kept by ``torch.optim.swa_utils.AveragedModel`` and saved with the policy.
            Measured at 0.999 (3 seeds, benchmarks/RESULTS.md): Door -> Hammer source 97.0 ->
            100%, target 94.7 -> 100%, deterioration 1.7 points (0.3 at lambda 0.25); Window
            unchanged at 100 / 100 / 0. Default 0 because every other row of the benchmarks was
            measured without it.
        optimizer_betas: Adam betas.
        optimizer_weight_decay: Adam weight decay.
        optimizer_grad_clip_norm: Gradient clipping norm applied by the trainer (0 disables).
    """

    n_obs_steps: int = 1
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.IDENTITY,
            "ACTION": NormalizationMode.IDENTITY,
        }
    )

    tasks: list[TaskSpec] = field(default_factory=list)
    target_tasks: list[str] = field(default_factory=list)

    # Architecture.
    embedding_dim: int = 64
    hidden_dim: int = 256
    num_hidden_layers: int = 2
    discriminator_input: str = "action"

    # Objective.
    bc_weight: float = 1.0
    contrastive_weight: float = 1.0
    adversarial_weight: float = 1.0
    source_noise_std: float = 1.0
    review_prob: float = 0.1
    review_schedule: str = "per_task"
    adapt_positive_pairs: bool = True
    state_normalization: str = "first_task"
    state_std_floor: float = 1e-2
    state_clip: float = 10.0

    # Training preset.
    optimizer_lr: float = 1e-4
    optimizer_betas: tuple[float, float] = (0.9, 0.999)
    optimizer_weight_decay: float = 0.0
    optimizer_grad_clip_norm: float = 10.0
    lr_schedule: str = "constant"
    lr_final_ratio: float = 0.01
    ema_decay: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.n_obs_steps != 1:
            raise ValueError(f"`n_obs_steps` must be 1 for repadapt, got {self.n_obs_steps}")
        if not 0.0 <= self.review_prob <= 1.0:
            raise ValueError(f"`review_prob` must lie in [0, 1], got {self.review_prob}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"`lr_schedule` must be one of {LR_SCHEDULES}, got {self.lr_schedule!r}")
        if not 0.0 < self.lr_final_ratio <= 1.0:
            raise ValueError(f"`lr_final_ratio` must lie in (0, 1], got {self.lr_final_ratio}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"`ema_decay` must lie in [0, 1), got {self.ema_decay}")
        if self.review_schedule not in REVIEW_SCHEDULES:
            raise ValueError(
                f"`review_schedule` must be one of {REVIEW_SCHEDULES}, got {self.review_schedule!r}"
            )
        if self.state_normalization not in STATE_NORMALIZATIONS:
            raise ValueError(
                f"`state_normalization` must be one of {STATE_NORMALIZATIONS}, "
                f"got {self.state_normalization!r}"
            )
        if self.discriminator_input not in DISCRIMINATOR_INPUTS:
            raise ValueError(
                f"`discriminator_input` must be one of {DISCRIMINATOR_INPUTS}, "
                f"got {self.discriminator_input!r}"
            )
        if self.state_std_floor < 0 or self.state_clip <= 0:
            raise ValueError(
                f"`state_std_floor` must be >= 0 and `state_clip` > 0, got {self.state_std_floor} "
                f"and {self.state_clip}"
            )
        for key, value in (("embedding_dim", self.embedding_dim), ("hidden_dim", self.hidden_dim)):
            if value < 1:
                raise ValueError(f"`{key}` must be a positive integer, got {value}")
        if self.num_hidden_layers < 1:
            raise ValueError(f"`num_hidden_layers` must be at least 1, got {self.num_hidden_layers}")
        for name in ("bc_weight", "contrastive_weight", "adversarial_weight"):
            if getattr(self, name) < 0:
                raise ValueError(f"`{name}` must be >= 0, got {getattr(self, name)}")
        if self.source_noise_std < 0:
            raise ValueError(f"`source_noise_std` must be >= 0, got {self.source_noise_std}")
        for kind in ("STATE", "ACTION"):
            mode = NormalizationMode(self.normalization_mapping.get(kind, NormalizationMode.IDENTITY))
            if mode is not NormalizationMode.IDENTITY:
                raise ValueError(
                    f"`normalization_mapping[{kind!r}]` must be IDENTITY, got {mode.value}: repadapt "
                    "normalises inside the policy with each task's own statistics"
                )
        self.tasks = [TaskSpec.from_dict(t) if isinstance(t, dict) else t for t in self.tasks]
        names = [t.name for t in self.tasks]
        if len(set(names)) != len(names):
            raise ValueError(f"`tasks` names must be unique, got {names}")
        unknown = [t for t in self.target_tasks if t not in names]
        if unknown:
            raise ValueError(f"`target_tasks` {unknown} are not among `tasks` {names}")

    # --- derived sizes ---------------------------------------------------------------------

    @property
    def task_names(self) -> list[str]:
        return [t.name for t in self.tasks]

    @property
    def source_tasks(self) -> list[str]:
        """The tasks reviewed during adaptation: every known task that is not a target."""
        return [t.name for t in self.tasks if t.name not in self.target_tasks]

    @property
    def max_state_dim(self) -> int:
        return max((t.state_dim for t in self.tasks), default=0)

    @property
    def max_action_dim(self) -> int:
        return max((t.action_dim for t in self.tasks), default=0)

    # --- LeRobot contract ------------------------------------------------------------------

    def get_optimizer_preset(self) -> AdamConfig:
        return AdamConfig(
            lr=self.optimizer_lr,
            betas=self.optimizer_betas,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> CosineDecayWithWarmupSchedulerConfig | None:
        if self.lr_schedule == "constant":
            return None
        # num_decay_steps above any run's --steps: LeRobot then fits the decay to the run's steps
        return CosineDecayWithWarmupSchedulerConfig(
            num_warmup_steps=0,
            num_decay_steps=10**12,
            peak_lr=self.optimizer_lr,
            decay_lr=self.optimizer_lr * self.lr_final_ratio,
        )

    def validate_features(self) -> None:
        state = (self.input_features or {}).get(OBS_STATE)
        if state is None or state.type is not FeatureType.STATE:
            raise ValueError(
                f"repadapt needs `{OBS_STATE}` among the input features, "
                f"got {list(self.input_features or {})}"
            )
        action = (self.output_features or {}).get(ACTION)
        if action is None or action.type is not FeatureType.ACTION:
            raise ValueError(
                f"repadapt needs `{ACTION}` among the output features, got {list(self.output_features or {})}"
            )
        if not self.tasks:
            raise ValueError(
                "repadapt knows no task: `tasks` is empty. Train on a dataset with meta/repadapt_tasks.json "
                "or load a checkpoint whose config.json lists its tasks"
            )

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> None:
        return None

    @property
    def reward_delta_indices(self) -> None:
        return None
