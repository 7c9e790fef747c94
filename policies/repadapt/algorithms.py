"""The paper's equations and algorithm lines, each in one named function.

Equations (section 4.1): :func:`negative_cosine_similarity` (d), :func:`contrastive_loss` (L_E),
:func:`adversarial_losses` (L_GD and the generator's reward), plus :func:`behaviour_cloning_loss`
(ours). Algorithms: :func:`algorithm1_step` (Algorithm 1, lines 7-10), :func:`algorithm2_branch`
(Algorithm 2, lines 9-10), :func:`algorithm2_review_step` (lines 11-14) and
:func:`algorithm2_target_step` (lines 16-19).

Everything works on :class:`StepBatch`: normalised, zero-padded states and expert actions with
masks that mark each sample's own task dimensions. No LeRobot imports here.

Line 11 of both algorithms ("update the parameters of E, G and D") and line 12/22 ("update the
policy with the reward") are one optimizer step on the summed loss: the terms are routed so that
D's loss reaches only D and G's loss only E and G (see :func:`adversarial_losses`).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor
from torch.autograd.function import once_differentiable
from torch.func import functional_call

from .networks import Discriminator, RepAdaptNetworks


@dataclass
class StepBatch:
    """One training batch as the objectives see it.

    Attributes:
        state: (B, S) normalised states, zero beyond each sample's own state dimension.
        action: (B, A) normalised expert actions â, zero beyond each sample's own action dimension.
        state_mask: (B, S) 1.0 on the sample's own state dimensions, 0.0 on padding.
        action_mask: (B, A) 1.0 on the sample's own action dimensions, 0.0 on padding.
        task_ids: (B,) index of each sample's task in the policy's task list.
    """

    state: Tensor
    action: Tensor
    state_mask: Tensor
    action_mask: Tensor
    task_ids: Tensor

    def select(self, keep: Tensor) -> StepBatch:
        return StepBatch(
            self.state[keep],
            self.action[keep],
            self.state_mask[keep],
            self.action_mask[keep],
            self.task_ids[keep],
        )

    def __len__(self) -> int:
        return self.state.shape[0]


@dataclass
class StepLosses:
    """The summed loss of one step and its terms (scalars; only ``total`` is back-propagated)."""

    total: Tensor
    contrastive: Tensor
    generator: Tensor
    discriminator: Tensor
    bc: Tensor
    d_accuracy: Tensor


# ---------------------------------------------------------------------------------------------
# Equations of section 4.1
# ---------------------------------------------------------------------------------------------


def negative_cosine_similarity(z_x: Tensor, z_y: Tensor, all_pairs: bool = False) -> Tensor:
    """d(z_x, z_y) = -(z_x . z_y) / (||z_x|| ||z_y||), paper section 4.1.1.

    The extracted text drops the minus sign; the paper calls d a *negative* cosine similarity and
    minimises it for same-task pairs. Row by row for (N, n) inputs, or with ``all_pairs`` the
    (N, M) matrix of every row of ``z_x`` against every row of ``z_y`` (one matmul).
    """
    if all_pairs:
        return -(F.normalize(z_x, dim=-1) @ F.normalize(z_y, dim=-1).T)
    return -F.cosine_similarity(z_x, z_y, dim=-1)


def contrastive_loss(
    z_x: Tensor,
    z_y: Tensor,
    same_task: Tensor | bool,
    pair_mask: Tensor | None = None,
    all_pairs: bool = False,
) -> Tensor:
    """L_E(z_x, z_y) = 1[x=y] d(z_x, z_y) + 1[x!=y] (-d(z_x, z_y)), paper section 4.1.1.

    The second member of each pair goes through stop-gradient (``z_y.detach()``), as the paper
    does for the noisy copy (section 4.1.3, Algorithm 1 line 8) and for the other task's
    embedding (Algorithm 2 lines 12 and 17): gradients reach E only through ``z_x``.

    Pairs are the rows of ``z_x`` and ``z_y`` side by side, or with ``all_pairs`` every row of
    ``z_x`` with every row of ``z_y``. ``same_task`` is the indicator 1[x=y] per pair (or one
    bool for all). The loss is the mean over the pairs, or over the pairs where ``pair_mask`` is
    true; with no such pair it is 0.
    """
    d = negative_cosine_similarity(z_x, z_y.detach(), all_pairs=all_pairs)
    same = torch.as_tensor(same_task, device=d.device)
    per_pair = torch.where(same, d, -d)
    if pair_mask is None:
        return per_pair.mean() if per_pair.numel() else per_pair.sum()
    weight = pair_mask.to(per_pair.dtype)
    return (per_pair * weight).sum() / weight.sum().clamp(min=1.0)


class _SharedAgentScore(torch.autograd.Function):
    """D(a) on G's action, computed once and used twice with its gradients routed apart.

    Returns the logits twice: D's loss uses the first, G's loss the second. In the backward pass
    the gradient of the first reaches only D's parameters (as if ``a`` were detached) and the
    gradient of the second only ``a`` (as if D's parameters were detached). This is exactly what
    two separate calls, ``D(a.detach())`` and ``functional_call(D, detached params, a)``, give
    (the same operations on the same values, so the same bits), with one forward pass of D
    instead of two. Not twice differentiable.
    """

    @staticmethod
    def forward(ctx, discriminator: Discriminator, state: Tensor | None, action: Tensor, *params: Tensor):
        names = [name for name, _ in discriminator.named_parameters()]
        with torch.enable_grad():
            leaves = [p.detach().requires_grad_(p.requires_grad) for p in params]
            action_leaf = action.detach().requires_grad_(action.requires_grad)
            weights = dict(zip(names, leaves, strict=True))
            logit = functional_call(discriminator, weights, (action_leaf, state))
        ctx.set_materialize_grads(False)
        ctx.inner = (logit, action_leaf, leaves)
        out = logit.detach()
        return out, out.clone()

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_for_d: Tensor | None, grad_for_g: Tensor | None):
        logit, action_leaf, leaves = ctx.inner
        grad_params: list[Tensor | None] = [None] * len(leaves)
        grad_action = None
        wanted = [i for i, leaf in enumerate(leaves) if leaf.requires_grad]
        if grad_for_d is not None and wanted and logit.requires_grad:
            grads = torch.autograd.grad(logit, [leaves[i] for i in wanted], grad_for_d, retain_graph=True)
            for i, grad in zip(wanted, grads, strict=True):
                grad_params[i] = grad
        if grad_for_g is not None and action_leaf.requires_grad:
            (grad_action,) = torch.autograd.grad(logit, action_leaf, grad_for_g, retain_graph=True)
        return None, None, grad_action, *grad_params


def _score_agent_action(discriminator: Discriminator, agent_action: Tensor, state: Tensor | None):
    """(logits for D's loss, logits for G's loss) of G's action: one D forward, routed gradients."""
    params = list(discriminator.parameters())
    needs_grad = agent_action.requires_grad or any(p.requires_grad for p in params)
    if not (torch.is_grad_enabled() and needs_grad):
        logit = discriminator(agent_action, state)
        return logit, logit
    return _SharedAgentScore.apply(discriminator, state, agent_action, *params)


def adversarial_losses(
    discriminator: Discriminator, expert_action: Tensor, agent_action: Tensor, state: Tensor | None = None
) -> tuple[Tensor, Tensor, Tensor]:
    """L_GD of paper section 4.1.2 as (D's loss, G's loss, D's accuracy).

    The paper writes min_G max_D E[log D(a)] + E[log(1 - D(â))] with the reward r = log D(â), in
    which the reward cannot depend on G: a typo. We take D as the probability that an action is
    the expert's, so D maximises log D(â) + log(1 - D(a)) and G's reward is r = log D(a) for its
    own action a = G(E(s)). Since a is differentiable, the "RL-based policy gradient" is the
    deterministic policy gradient through D: G's loss is -log D(G(E(s))) (the non-saturating GAN
    loss). Logs of sigmoids are computed from logits (``logsigmoid``) for stability.

    Routing: D's loss reaches only D's parameters (as with ``agent_action.detach()``), G's loss
    only what produced ``agent_action`` (E and G), never D (as with D's parameters detached). One
    optimizer on the sum of both therefore plays the min-max game. D(a) is computed once for both
    losses and its gradients are routed apart in the backward pass (:class:`_SharedAgentScore`).

    Args:
        discriminator: D, returning logits.
        expert_action: (B, A) expert actions â.
        agent_action: (B, A) generated actions a = G(E(s)), still attached to E and G.
        state: (B, S) states when D scores (state, action) pairs, else None.
    """
    state_in = None if state is None else state.detach()
    logit_expert = discriminator(expert_action, state_in)
    logit_agent, logit_for_g = _score_agent_action(discriminator, agent_action, state_in)
    loss_d = -(F.logsigmoid(logit_expert).mean() + F.logsigmoid(-logit_agent).mean())
    loss_g = -F.logsigmoid(logit_for_g).mean()

    correct = torch.cat([(logit_expert > 0), (logit_agent < 0)]).float()
    return loss_d, loss_g, correct.mean().detach()


def behaviour_cloning_loss(agent_action: Tensor, expert_action: Tensor, action_mask: Tensor) -> Tensor:
    """Masked mean squared error between G's and the expert's actions (not in the paper).

    Averaged over each sample's own action dimensions only. The probe found the adversarial
    objective alone learns almost nothing offline; ``bc_weight`` scales this term, 0 disables it.
    """
    sq = (agent_action - expert_action).pow(2) * action_mask
    return sq.sum() / action_mask.sum().clamp(min=1.0)


def noisy_state_copy(state: Tensor, state_mask: Tensor, noise_std: float) -> Tensor:
    """s' = s + mu with mu ~ N(0, noise_std^2), paper section 4.1.3 (paper: N(0, 1)).

    Noise lands on the sample's own state dimensions only; padding stays zero. Draws from the
    global torch RNG, which LeRobot's ``set_seed`` seeds and its checkpoints save.
    """
    return state + noise_std * torch.randn_like(state) * state_mask


# ---------------------------------------------------------------------------------------------
# Algorithms
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LossWeights:
    """Weights of the objective's terms: L = c * L_E + a * L_GD + b * BC.

    The paper's objective (section 4.1.3) is c = a = 1, b = 0. Setting c = a = 0 leaves plain
    behaviour cloning with the same networks, the simplest rival (a baseline, and the ablations
    of the contrastive and adversarial terms). A term of weight 0 is not computed at all.
    """

    contrastive: float = 1.0
    adversarial: float = 1.0
    bc: float = 1.0


def _imitation_terms(
    nets: RepAdaptNetworks, batch: StepBatch, z: Tensor, adversarial: bool = True
) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """a = G(z) and the L_GD and BC terms on it; returns (a, loss_d, loss_g, bc, d_accuracy)."""
    agent_action = nets.generator(z) * batch.action_mask
    if adversarial:
        state = batch.state if nets.discriminator.use_state else None
        loss_d, loss_g, accuracy = adversarial_losses(nets.discriminator, batch.action, agent_action, state)
    else:
        loss_d = loss_g = accuracy = torch.zeros((), device=z.device)
    bc = behaviour_cloning_loss(agent_action, batch.action, batch.action_mask)
    return agent_action, loss_d, loss_g, bc, accuracy


def _weighted_total(
    weights: LossWeights, loss_e: Tensor, loss_g: Tensor, loss_d: Tensor, bc: Tensor
) -> Tensor:
    return weights.contrastive * loss_e + weights.adversarial * (loss_g + loss_d) + weights.bc * bc


def _zero_losses(nets: RepAdaptNetworks) -> StepLosses:
    """All-zero losses still attached to every parameter (so ``backward`` works and does nothing)."""
    zero = sum(p.sum() for p in nets.parameters()) * 0.0
    z = zero.detach()
    return StepLosses(zero, z, z, z, z, z)


def algorithm1_step(
    nets: RepAdaptNetworks,
    batch: StepBatch,
    noise_std: float,
    bc_weight: float,
    weights: LossWeights | None = None,
) -> StepLosses:
    """One iteration of Algorithm 1 (training on the source task), lines 7-10.

    line 7:  z = E(s)
    line 8:  z' = stopgrad(E(s + mu))       (the noisy copy is never fed to G)
    line 9:  a = G(z)
    line 10: L = L_E(z, z') + L_GD(â, a)    (+ bc_weight * BC, ours)

    A batch with several tasks is joint training (a baseline, not in the paper): besides the
    noise-copy positives, every pair of samples of different tasks is a negative pair, the second
    member under stop-gradient. Positive and negative pairs are averaged separately and summed,
    so the B^2 negative pairs do not drown the B positive ones. ``weights`` (default: the paper's
    c = a = 1, with ``bc_weight`` as b) scale the terms.
    """
    weights = weights or LossWeights(bc=bc_weight)
    z = nets.encoder(batch.state)
    loss_e = torch.zeros((), device=z.device)
    if weights.contrastive:
        with torch.no_grad():
            z_noisy = nets.encoder(noisy_state_copy(batch.state, batch.state_mask, noise_std))
        loss_e = contrastive_loss(z, z_noisy, True)
        if len(batch) and bool((batch.task_ids != batch.task_ids[0]).any()):  # several tasks: joint
            different = batch.task_ids[:, None] != batch.task_ids[None, :]
            loss_e = loss_e + contrastive_loss(z, z, False, pair_mask=different, all_pairs=True)
    _, loss_d, loss_g, bc, accuracy = _imitation_terms(nets, batch, z, bool(weights.adversarial))
    total = _weighted_total(weights, loss_e, loss_g, loss_d, bc)
    return StepLosses(total, loss_e.detach(), loss_g.detach(), loss_d.detach(), bc.detach(), accuracy)


def review_probability(review_prob: float, num_reviewed: int, num_targets: int, schedule: str) -> float:
    """Algorithm 2's lambda when the policy knows several tasks (a departure: the paper has one).

    The paper reviews its one source task with probability lambda. With k known tasks and m
    targets, "shared" keeps lambda for all k together (each then gets about lambda / k of the
    iterations); "per_task" gives each known task the weight lambda and each target 1 - lambda,
    so the review branch is taken with p = k lambda / (k lambda + m (1 - lambda)): every known
    task keeps the source's share of the two-task case relative to the target. For k = m = 1
    both are lambda exactly.
    """
    if schedule == "shared" or num_reviewed == 0:
        return review_prob
    reviewed, learned = num_reviewed * review_prob, num_targets * (1.0 - review_prob)
    return reviewed / (reviewed + learned) if reviewed + learned > 0 else review_prob


def algorithm2_branch(review_prob: float, generator: torch.Generator | None = None) -> bool:
    """Algorithm 2, lines 9-10: n ~ U(0, 1); review the source task if n < lambda.

    ``review_prob`` is lambda (paper: 0.1). lambda = 0 never reviews (plain fine-tuning on the
    target); lambda = 1 always reviews. Draws from ``generator`` or the global torch RNG.
    """
    n = torch.rand((), generator=generator).item()
    return n < review_prob


def _algorithm2_step(
    nets: RepAdaptNetworks,
    batch: StepBatch,
    learned: Tensor,
    noise_std: float,
    bc_weight: float,
    positive_pairs: bool,
    weights: LossWeights | None = None,
) -> StepLosses:
    """Shared body of Algorithm 2's two branches: learn the ``learned`` samples, repel the rest.

    z = E(s_learned); z_other = stopgrad(E(s_other)); a = G(z);
    L = L_E(z, z_other) + L_GD(â_learned, a)  (+ positives, + BC, see the callers).
    """
    weights = weights or LossWeights(bc=bc_weight)
    if not bool(learned.any()):
        return _zero_losses(nets)
    mine, other = batch.select(learned), batch.select(~learned)
    z = nets.encoder(mine.state)
    loss_e = torch.zeros((), device=z.device)
    if weights.contrastive and len(other) > 0:
        with torch.no_grad():
            z_other = nets.encoder(other.state)
        loss_e = loss_e + contrastive_loss(z, z_other, False, all_pairs=True)
    if weights.contrastive and positive_pairs:
        with torch.no_grad():
            z_noisy = nets.encoder(noisy_state_copy(mine.state, mine.state_mask, noise_std))
        loss_e = loss_e + contrastive_loss(z, z_noisy, True)
    _, loss_d, loss_g, bc, accuracy = _imitation_terms(nets, mine, z, bool(weights.adversarial))
    total = _weighted_total(weights, loss_e, loss_g, loss_d, bc)
    return StepLosses(total, loss_e.detach(), loss_g.detach(), loss_d.detach(), bc.detach(), accuracy)


def algorithm2_review_step(
    nets: RepAdaptNetworks,
    batch: StepBatch,
    is_source: Tensor,
    noise_std: float,
    bc_weight: float,
    positive_pairs: bool,
    weights: LossWeights | None = None,
) -> StepLosses:
    """Algorithm 2, review branch (lines 11-14): relearn the source task.

    line 11: z_S = E(s_S)
    line 12: z_T = stopgrad(E(s_T))
    line 13: a_S = G(z_S)
    line 14: L = L_E(z_S, z_T) + L_GD(â_S, a_S)    (x != y: source and target pushed apart)

    The source and target samples are the batch's own (``is_source`` marks them); every
    (source, target) pair is a negative pair. Departure: with ``positive_pairs`` the noise-copy
    positive term of Algorithm 1 is added, L_E(z_S, stopgrad(E(s_S + mu))); the paper's
    Algorithm 2 has negatives only, under which the embedding can only repel. Plus
    ``bc_weight`` * BC as in Algorithm 1.
    """
    return _algorithm2_step(nets, batch, is_source, noise_std, bc_weight, positive_pairs, weights)


def algorithm2_target_step(
    nets: RepAdaptNetworks,
    batch: StepBatch,
    is_source: Tensor,
    noise_std: float,
    bc_weight: float,
    positive_pairs: bool,
    weights: LossWeights | None = None,
) -> StepLosses:
    """Algorithm 2, target branch (lines 16-19): learn the target task; the mirror of the review.

    line 16: z_T = E(s_T)
    line 17: z_S = stopgrad(E(s_S))
    line 18: a_T = G(z_T)
    line 19: L = L_E(z_T, z_S) + L_GD(â_T, a_T)

    Same departures as :func:`algorithm2_review_step` (noise-copy positives, BC).
    """
    return _algorithm2_step(nets, batch, ~is_source, noise_std, bc_weight, positive_pairs, weights)
