"""The experiment's configuration and its methods (the agent and the baselines)."""

from __future__ import annotations

from dataclasses import dataclass, field

from dataset_tools.tasks import PAIRS, get_task
from eval.protocol.flag_checks import require_at_least, require_probability


@dataclass
class ExperimentConfig:
    """``repadapt-experiment``: the paper's protocol (section 5.1) on one task pair.

    Args:
        pair: ``pendulum-cartpole``, ``window``, ``door-hammer`` or ``SOURCE:TARGET`` of registry tasks.
        output_dir: where everything goes; running the same command again resumes.
        seeds: one full repetition of the protocol per seed (data, training, evaluation).
        review_prob: lambda of Algorithm 2 for the agent (paper: 0.1).
        preset: ``default`` (our measured defaults) or ``paper`` (the paper's losses as written:
            no behaviour cloning, D sees the action only).
        source_episodes, target_episodes: demonstrations per task (paper: 30 and 15).
        eval_episodes: evaluation episodes per policy and task (paper: 100).
        source_steps, adapt_steps, batch_size: optimizer steps of source learning and adaptation.
        curve_every, curve_episodes: evaluate adaptation checkpoints every this many steps, on
            this many episodes per task (the paper's Figure 3).
        methods: which of ``METHODS`` to run (``repadapt_lambda<λ>`` names the agent adapted with
            that λ, e.g. ``repadapt_lambda0.25``).
        lambdas: extra λ values for the review sweep (section 4.2's trade-off): each adds the
            method ``repadapt_lambda<λ>`` from the agent's source checkpoint; λ = 0 and
            ``review_prob`` are ``repadapt_finetune`` and ``repadapt``.
        ablation_seeds: the seeds the ablations (``ABLATIONS``) and the λ sweep's methods run on
            (default: every seed).
        report_only: write ``results.json`` and ``report.md`` from the stages finished so far and
            run nothing (a method with an unfinished stage is left out); works while a run holds
            the output directory.
        expert_noise: action noise of the experts when recording (fraction of the action range).
        act_steps: lerobot-train steps of each ACT stage (LeRobot's loader is slow: ~5 steps/s).
        ppo_steps: environment steps of each PPO stage (source, then target).
        rerun_episodes: evaluation episodes of each final policy logged to Rerun.
        eval_batch_size: parallel simulators per evaluation.
        jobs: seeds run at the same time, each in its own single-threaded process (3 processes kept
            this machine's 2 cores busy while one of them waited on I/O or start-up).
    """

    pair: str = "pendulum-cartpole"
    output_dir: str = "outputs/pendulum-cartpole"
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    review_prob: float = 0.1
    preset: str = "default"
    source_episodes: int = 30
    target_episodes: int = 15
    eval_episodes: int = 100
    source_steps: int = 3000
    adapt_steps: int = 9000
    batch_size: int = 256
    curve_every: int = 1500
    curve_episodes: int = 10
    methods: list[str] = field(
        default_factory=lambda: [
            "repadapt",
            "repadapt_paper",
            "repadapt_finetune",
            "bc_finetune",
            "bc_review",
            "joint",
            "act_finetune",
            "expert",
            "ppo_finetune",
            "no_contrastive",
            "no_adversarial",
        ]
    )
    lambdas: list[float] = field(default_factory=list)
    ablation_seeds: list[int] | None = None
    report_only: bool = False
    expert_noise: float = 0.1
    act_steps: int = 200
    ppo_steps: int = 20_000
    rerun_episodes: int = 2
    eval_batch_size: int = 10
    jobs: int = 3

    def __post_init__(self) -> None:
        self.source_task, self.target_task = resolve_pair(self.pair)
        require_probability("review_prob", self.review_prob)
        if self.preset not in PRESETS:
            raise ValueError(f"--preset must be one of {', '.join(PRESETS)}, got {self.preset!r}")
        unknown = [m for m in self.methods if not is_method(m)]
        if unknown:
            raise ValueError(
                f"--methods: unknown {unknown}; choose from {', '.join(METHODS)} or repadapt_lambda<λ>"
            )
        bad = [lam for lam in self.lambdas if not 0.0 <= lam <= 1.0]
        if bad:
            raise ValueError(f"--lambdas must lie in [0, 1], got {bad}")
        self.methods = self.methods + [
            name for name in (lambda_method_name(lam) for lam in self.lambdas) if name not in self.methods
        ]
        require_at_least(
            self,
            (
                "source_episodes",
                "target_episodes",
                "eval_episodes",
                "source_steps",
                "adapt_steps",
                "batch_size",
                "curve_every",
                "curve_episodes",
                "eval_batch_size",
            ),
            1,
        )
        if not self.seeds:
            raise ValueError("--seeds must name at least one seed")

    @property
    def pair_name(self) -> str:
        for name, tasks in PAIRS.items():
            if tasks == (self.source_task, self.target_task):
                return name
        return f"{self.source_task}:{self.target_task}"


def resolve_pair(pair: str) -> tuple[str, str]:
    if pair in PAIRS:
        return PAIRS[pair]
    if ":" in pair:
        source, target = pair.split(":", 1)
        get_task(source), get_task(target)  # raise for unknown names
        if source == target:
            raise ValueError(f"--pair={pair}: source and target must differ")
        return source, target
    raise ValueError(f"--pair={pair!r}: choose {', '.join(PAIRS)} or SOURCE:TARGET of registry tasks")


# Policy flags of each preset (lerobot-train style, applied to --policy.*).
PRESETS: dict[str, dict[str, str]] = {
    "default": {},
    "paper": {"bc_weight": "0.0", "discriminator_input": "action"},
}


@dataclass(frozen=True)
class Method:
    """A way of learning the pair: the agent, or a baseline under the same protocol and data.

    ``source`` names the source training a method starts from (methods sharing it share the
    checkpoint); ``review`` is True for lambda = ``review_prob``, False for lambda = 0, and
    ``review_prob`` fixes lambda whatever ``--review_prob`` says (the sweep's methods).
    """

    name: str
    label: str
    kind: str  # "repadapt" (our trainer), "joint", "act", "expert", "ppo"
    source: str | None = None
    review: bool = False
    source_flags: dict[str, str] = field(default_factory=dict)
    review_prob: float | None = None


BC_ONLY = {"contrastive_weight": "0.0", "adversarial_weight": "0.0", "bc_weight": "1.0"}
METHODS: dict[str, Method] = {
    "repadapt": Method("repadapt", "Agent + repetition adaptation (ours)", "repadapt", "agent", True),
    "repadapt_paper": Method(
        "repadapt_paper",
        "Agent, the paper's losses as written (preset paper) + review",
        "repadapt",
        "paper",
        True,
        PRESETS["paper"],
    ),
    "no_contrastive": Method(
        "no_contrastive",
        "Ablation: agent without L_E (contrastive off) + review",
        "repadapt",
        "no_contrastive",
        True,
        {"contrastive_weight": "0.0"},
    ),
    "no_adversarial": Method(
        "no_adversarial",
        "Ablation: agent without L_GD (adversarial off) + review",
        "repadapt",
        "no_adversarial",
        True,
        {"adversarial_weight": "0.0"},
    ),
    "repadapt_cosine": Method(
        "repadapt_cosine",
        "Agent, cosine learning-rate decay (--policy.lr_schedule=cosine) + review",
        "repadapt",
        "cosine",
        True,
        {"lr_schedule": "cosine"},
    ),
    "repadapt_light_adversarial": Method(
        "repadapt_light_adversarial",
        "Agent, L_GD weighted 0.1 (--policy.adversarial_weight=0.1) + review",
        "repadapt",
        "light_adversarial",
        True,
        {"adversarial_weight": "0.1"},
    ),
    "repadapt_averaged": Method(
        "repadapt_averaged",
        "Agent, E and G weights averaged (--policy.ema_decay=0.999) + review",
        "repadapt",
        "averaged",
        True,
        {"ema_decay": "0.999"},
    ),
    "repadapt_finetune": Method(
        "repadapt_finetune", "Agent + fine-tuning (λ = 0)", "repadapt", "agent", False
    ),
    "bc_finetune": Method("bc_finetune", "Behaviour cloning + fine-tuning", "repadapt", "bc", False, BC_ONLY),
    "bc_review": Method("bc_review", "Behaviour cloning + review (λ)", "repadapt", "bc", True, BC_ONLY),
    "joint": Method("joint", "Agent, joint training on both tasks", "joint"),
    "act_finetune": Method("act_finetune", "LeRobot ACT (small) + fine-tuning", "act"),
    "expert": Method("expert", "Expert", "expert"),
    "ppo_finetune": Method("ppo_finetune", "PPO (stable-baselines3) + fine-tuning", "ppo"),
}


LAMBDA_PREFIX = "repadapt_lambda"
# Other methods at another λ, from the same source: ``<prefix><λ>``.
LAMBDA_VARIANTS = {"repadapt_averaged_lambda": "repadapt_averaged", "bc_review_lambda": "bc_review"}
ABLATIONS = ("no_contrastive", "no_adversarial")


def lambda_method_name(lam: float) -> str:
    return f"{LAMBDA_PREFIX}{lam:g}"


def _lambda_in(name: str, prefix: str) -> float | None:
    """λ of a method named ``<prefix><λ>``, or None when the name is not one."""
    if not name.startswith(prefix):
        return None
    try:
        lam = float(name[len(prefix) :])
    except ValueError:
        return None
    return lam if 0.0 <= lam <= 1.0 else None


def lambda_variant_of(name: str) -> str | None:
    """The method that ``name`` runs at another λ (a ``LAMBDA_VARIANTS`` name), or None."""
    for prefix, base in LAMBDA_VARIANTS.items():
        if _lambda_in(name, prefix) is not None:
            return base
    return None


def get_method(name: str) -> Method:
    """A method by name: one of ``METHODS``, ``repadapt_lambda<λ>`` (the agent with that λ, the
    λ sweep) or a ``LAMBDA_VARIANTS`` name (that method with that λ, from the same source)."""
    if name in METHODS:
        return METHODS[name]
    if (lam := _lambda_in(name, LAMBDA_PREFIX)) is not None:
        return Method(name, f"Agent + review, λ = {lam:g}", "repadapt", "agent", True, review_prob=lam)
    for prefix, base_name in LAMBDA_VARIANTS.items():
        if (lam := _lambda_in(name, prefix)) is not None:
            base = METHODS[base_name]
            label = f"{base.label.replace(' (λ)', '')}, λ = {lam:g}"
            return Method(name, label, base.kind, base.source, True, base.source_flags, review_prob=lam)
    raise KeyError(name)


def is_ablation(name: str) -> bool:
    """The ablations and the λ sweep's methods (``--ablation_seeds`` picks the seeds they run on)."""
    return name in ABLATIONS or name.startswith(LAMBDA_PREFIX)


def is_method(name: str) -> bool:
    try:
        get_method(name)
    except KeyError:
        return False
    return True
