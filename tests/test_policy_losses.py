"""The paper's equations and algorithm steps against hand-computed values and gradient routing."""

import math

import pytest
import torch

from policies.repadapt.algorithms import (
    LossWeights,
    StepBatch,
    adversarial_losses,
    algorithm1_step,
    algorithm2_branch,
    algorithm2_review_step,
    algorithm2_target_step,
    behaviour_cloning_loss,
    contrastive_loss,
    negative_cosine_similarity,
    noisy_state_copy,
    review_probability,
)
from policies.repadapt.networks import Discriminator, RepAdaptNetworks


def log_sigmoid(x: float) -> float:
    return -math.log1p(math.exp(-x))


def small_nets(use_state: bool = False, seed: int = 0) -> RepAdaptNetworks:
    torch.manual_seed(seed)
    return RepAdaptNetworks(4, 2, 8, 16, 2, discriminator_uses_state=use_state)


def two_task_batch(n_source: int = 5, n_target: int = 3, seed: int = 1) -> tuple[StepBatch, torch.Tensor]:
    """Source task: 3 state dims, 1 action dim; target: 4 and 2 (padded to 4 and 2)."""
    gen = torch.Generator().manual_seed(seed)
    n = n_source + n_target
    is_source = torch.tensor([True] * n_source + [False] * n_target)
    state_mask = torch.ones(n, 4)
    state_mask[is_source, 3] = 0.0
    action_mask = torch.ones(n, 2)
    action_mask[is_source, 1] = 0.0
    state = torch.randn(n, 4, generator=gen) * state_mask
    action = torch.randn(n, 2, generator=gen) * action_mask
    batch = StepBatch(state, action, state_mask, action_mask, (~is_source).long())
    return batch, is_source


def test_negative_cosine_similarity_matches_hand_value():
    d = negative_cosine_similarity(torch.tensor([1.0, 0.0]), torch.tensor([1.0, 1.0]))
    assert d.item() == pytest.approx(-1 / math.sqrt(2))


def test_contrastive_loss_pulls_same_task_pairs_and_pushes_different_task_pairs():
    z_x = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    z_y = torch.tensor([[1.0, 1.0], [0.0, 2.0]])
    # same-task pair: d = -cos = -1/sqrt(2); different-task pair: -d = cos = 1.
    loss = contrastive_loss(z_x, z_y, torch.tensor([True, False]))
    assert loss.item() == pytest.approx((-1 / math.sqrt(2) + 1.0) / 2)


def test_contrastive_loss_averages_only_masked_pairs_of_a_broadcast_matrix():
    z = torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    mask = torch.tensor([[False, True, False], [False, False, True], [False, False, False]])
    loss = contrastive_loss(z, z, False, pair_mask=mask, all_pairs=True)
    assert contrastive_loss(z[:, None], z[None, :], False, pair_mask=mask).item() == pytest.approx(
        loss.item()
    )
    # pairs (0, 1): cos 0; (1, 2): cos 1/sqrt(2); different task -> loss = +cos.
    assert loss.item() == pytest.approx((0.0 + 1 / math.sqrt(2)) / 2)


def test_contrastive_loss_stops_the_gradient_through_the_second_member():
    z_x = torch.tensor([[1.0, 2.0]], requires_grad=True)
    z_y = torch.tensor([[2.0, -1.0]], requires_grad=True)
    contrastive_loss(z_x, z_y, True).backward()
    assert z_y.grad is None
    assert z_x.grad is not None and z_x.grad.abs().sum() > 0


def test_encoder_gets_no_gradient_through_the_noisy_copy():
    nets = small_nets()
    state = torch.randn(6, 4)
    noisy = state + torch.randn(6, 4)
    contrastive_loss(nets.encoder(state), nets.encoder(noisy), True).backward()
    got = [p.grad.clone() for p in nets.encoder.parameters()]
    nets.zero_grad()
    constant = nets.encoder(noisy).detach()
    (-torch.nn.functional.cosine_similarity(nets.encoder(state), constant, dim=-1)).mean().backward()
    for g, ref in zip(got, nets.encoder.parameters(), strict=True):
        torch.testing.assert_close(g, ref.grad)
    # and the gradient would differ if z' were not stopped
    nets.zero_grad()
    (
        -torch.nn.functional.cosine_similarity(nets.encoder(state), nets.encoder(noisy), dim=-1)
    ).mean().backward()
    assert any(not torch.allclose(g, p.grad) for g, p in zip(got, nets.encoder.parameters(), strict=True))


def hand_discriminator() -> Discriminator:
    """logit = relu(a): action_in = identity, body = identity."""
    d = Discriminator(action_dim=1, state_dim=1, hidden_dim=1, num_hidden_layers=1, use_state=False)
    with torch.no_grad():
        d.action_in.weight.fill_(1.0)
        d.action_in.bias.zero_()
        d.body[1][0].weight.fill_(1.0)
        d.body[1][0].bias.zero_()
    return d


def test_adversarial_losses_match_hand_computed_values():
    expert = torch.tensor([[2.0], [1.0]])
    agent = torch.tensor([[0.5], [-1.0]])
    loss_d, loss_g, accuracy = adversarial_losses(hand_discriminator(), expert, agent)
    # logits: expert 2, 1; agent 0.5, relu(-1) = 0
    want_d = -((log_sigmoid(2.0) + log_sigmoid(1.0)) / 2 + (log_sigmoid(-0.5) + log_sigmoid(0.0)) / 2)
    want_g = -(log_sigmoid(0.5) + log_sigmoid(0.0)) / 2
    assert loss_d.item() == pytest.approx(want_d, rel=1e-6)
    assert loss_g.item() == pytest.approx(want_g, rel=1e-6)
    # expert logits > 0: both right; agent logits 0.5 and 0 are not < 0: both wrong
    assert accuracy.item() == pytest.approx(0.5)


def test_discriminator_loss_reaches_only_the_discriminator():
    nets = small_nets(use_state=True)
    state, expert = torch.randn(8, 4), torch.randn(8, 2)
    agent = nets.generator(nets.encoder(state))
    loss_d, _, _ = adversarial_losses(nets.discriminator, expert, agent, state)
    loss_d.backward()
    assert all(p.grad is None for p in [*nets.encoder.parameters(), *nets.generator.parameters()])
    assert all(p.grad is not None for p in nets.discriminator.parameters())


def test_generator_loss_reaches_only_the_encoder_and_generator():
    nets = small_nets(use_state=True)
    state, expert = torch.randn(8, 4), torch.randn(8, 2)
    agent = nets.generator(nets.encoder(state))
    _, loss_g, _ = adversarial_losses(nets.discriminator, expert, agent, state)
    loss_g.backward()
    assert all(p.grad is None for p in nets.discriminator.parameters())
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in nets.generator.parameters())
    assert all(p.grad is not None for p in nets.encoder.parameters())


def test_behaviour_cloning_loss_ignores_padded_dimensions():
    agent = torch.tensor([[1.0, 5.0], [0.0, 2.0]])
    expert = torch.tensor([[0.0, 0.0], [1.0, 0.0]])
    mask = torch.tensor([[1.0, 0.0], [1.0, 1.0]])
    # squared errors on own dims: 1, 1, 4 -> mean 2
    assert behaviour_cloning_loss(agent, expert, mask).item() == pytest.approx(2.0)


def test_noisy_copy_leaves_padding_at_zero():
    state = torch.zeros(100, 4)
    mask = torch.ones(100, 4)
    mask[:, 3] = 0
    noisy = noisy_state_copy(state, mask, 1.0)
    assert torch.all(noisy[:, 3] == 0)
    assert noisy[:, :3].std().item() == pytest.approx(1.0, abs=0.15)


def test_review_branch_frequency_matches_lambda():
    gen = torch.Generator().manual_seed(0)
    draws = 20_000
    reviews = sum(algorithm2_branch(0.1, gen) for _ in range(draws))
    assert reviews / draws == pytest.approx(0.1, abs=0.01)
    assert not any(algorithm2_branch(0.0, gen) for _ in range(1000))
    assert all(algorithm2_branch(1.0, gen) for _ in range(1000))


def test_review_probability_by_schedule_matches_hand_values():
    assert review_probability(0.1, 1, 1, "shared") == review_probability(0.1, 1, 1, "per_task") == 0.1
    assert review_probability(0.1, 9, 1, "shared") == 0.1
    assert review_probability(0.1, 9, 1, "per_task") == pytest.approx(0.9 / 1.8)
    assert review_probability(0.25, 3, 2, "per_task") == pytest.approx(0.75 / (0.75 + 1.5))
    assert review_probability(0.0, 5, 1, "per_task") == 0.0
    assert review_probability(1.0, 5, 1, "per_task") == 1.0
    assert review_probability(0.3, 0, 1, "per_task") == 0.3


def test_algorithm1_step_sums_its_terms():
    nets = small_nets()
    batch, _ = two_task_batch()
    single = batch.select(torch.arange(5))
    losses = algorithm1_step(nets, single, noise_std=1.0, bc_weight=0.5)
    want = losses.contrastive + losses.generator + losses.discriminator + 0.5 * losses.bc
    assert losses.total.item() == pytest.approx(want.item(), rel=1e-6)


def test_joint_training_pushes_different_tasks_apart():
    nets = small_nets()
    batch, _ = two_task_batch()
    torch.manual_seed(3)
    joint = algorithm1_step(nets, batch, noise_std=0.0, bc_weight=0.0)
    z = nets.encoder(batch.state).detach()
    different = batch.task_ids[:, None] != batch.task_ids[None, :]
    cos = torch.nn.functional.cosine_similarity(z[:, None], z[None, :], dim=-1)
    # noise 0: positives have cos 1 (loss -1); negatives add the mean cross-task cosine
    assert joint.contrastive.item() == pytest.approx(-1.0 + cos[different].mean().item(), abs=1e-5)


@pytest.mark.parametrize("step", [algorithm2_review_step, algorithm2_target_step])
def test_adaptation_step_gives_no_gradient_to_the_other_tasks_states(step):
    nets = small_nets(use_state=True)
    batch, is_source = two_task_batch()
    batch.state.requires_grad_(True)
    step(nets, batch, is_source, noise_std=1.0, bc_weight=1.0, positive_pairs=True).total.backward()
    learned = is_source if step is algorithm2_review_step else ~is_source
    grad = batch.state.grad.abs().sum(dim=1)
    assert torch.all(grad[~learned] == 0)
    assert torch.all(grad[learned] > 0)


def test_adaptation_without_positive_pairs_has_only_the_negative_term():
    nets = small_nets()
    batch, is_source = two_task_batch()
    losses = algorithm2_review_step(
        nets, batch, is_source, noise_std=1.0, bc_weight=1.0, positive_pairs=False
    )
    z_s, z_t = nets.encoder(batch.state[is_source]), nets.encoder(batch.state[~is_source])
    cos = torch.nn.functional.cosine_similarity(z_s[:, None], z_t[None], dim=-1)
    assert losses.contrastive.item() == pytest.approx(cos.mean().item(), abs=1e-6)


def test_adaptation_step_with_no_sample_to_learn_is_zero_and_backpropagates():
    nets = small_nets()
    batch, is_source = two_task_batch()
    only_source = batch.select(is_source)
    losses = algorithm2_target_step(nets, only_source, torch.ones(5, dtype=torch.bool), 1.0, 1.0, True)
    assert losses.total.item() == 0.0
    losses.total.backward()
    assert all(p.grad is not None and torch.all(p.grad == 0) for p in nets.parameters())


def test_behaviour_cloning_only_weights_train_g_on_bc_and_never_touch_d():
    nets = small_nets()
    batch, is_source = two_task_batch()
    bc_only = LossWeights(contrastive=0.0, adversarial=0.0, bc=1.0)
    for losses in (
        algorithm1_step(nets, batch.select(torch.arange(5)), 1.0, 1.0, bc_only),
        algorithm2_target_step(nets, batch, is_source, 1.0, 1.0, True, bc_only),
    ):
        nets.zero_grad()
        losses.total.backward()
        assert losses.contrastive.item() == 0 and losses.discriminator.item() == 0
        assert losses.total.item() == pytest.approx(losses.bc.item(), rel=1e-6)
        assert all(p.grad is None or not p.grad.any() for p in nets.discriminator.parameters())
        assert any(p.grad is not None and p.grad.any() for p in nets.generator.parameters())


def test_loss_weights_scale_each_term():
    nets = small_nets()
    single = two_task_batch()[0].select(torch.arange(5))
    torch.manual_seed(0)
    losses = algorithm1_step(nets, single, 1.0, 0.0, LossWeights(contrastive=2.0, adversarial=0.5, bc=3.0))
    want = 2.0 * losses.contrastive + 0.5 * (losses.generator + losses.discriminator) + 3.0 * losses.bc
    assert losses.total.item() == pytest.approx(want.item(), rel=1e-6)


def reference_adversarial_losses(discriminator, expert_action, agent_action, state=None):
    """The three-forward formulation the shared D(a) call replaced: D(â), D(a.detach()), and D(a)
    with detached parameters for G's loss."""
    from torch.func import functional_call

    state_in = None if state is None else state.detach()
    logit_expert = discriminator(expert_action, state_in)
    logit_agent = discriminator(agent_action.detach(), state_in)
    loss_d = -(
        torch.nn.functional.logsigmoid(logit_expert).mean()
        + torch.nn.functional.logsigmoid(-logit_agent).mean()
    )
    frozen = {name: p.detach() for name, p in discriminator.named_parameters()}
    loss_g = -torch.nn.functional.logsigmoid(functional_call(discriminator, frozen, (agent_action, state_in)))
    correct = torch.cat([(logit_expert > 0), (logit_agent < 0)]).float()
    return loss_d, loss_g.mean(), correct.mean().detach()


def _step_and_grads(nets, run):
    nets.zero_grad(set_to_none=True)
    torch.manual_seed(7)  # the noisy copy's draw
    losses = run()
    losses.total.backward()
    return losses, {name: p.grad.clone() for name, p in nets.named_parameters() if p.grad is not None}


@pytest.mark.parametrize("autocast", [False, True], ids=["float32", "bf16-autocast"])
@pytest.mark.parametrize("use_state", [False, True])
@pytest.mark.parametrize("algorithm", ["algorithm1", "review", "target"])
def test_shared_discriminator_call_gives_the_same_bits_as_three_forwards(
    monkeypatch, use_state, algorithm, autocast
):
    """One D forward on G's action with routed gradients equals the separate calls exactly: the
    same losses and the same gradient of every parameter, at the policy's real sizes (and under
    the bfloat16 autocast of ``--policy.use_amp``)."""
    import policies.repadapt.algorithms as algorithms

    torch.manual_seed(0)
    nets = RepAdaptNetworks(4, 2, 64, 256, 2, discriminator_uses_state=use_state)
    batch, is_source = two_task_batch(160, 96)

    def run():
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
            if algorithm == "algorithm1":
                return algorithm1_step(nets, batch.select(is_source), 1.0, 1.0)
            step = algorithm2_review_step if algorithm == "review" else algorithm2_target_step
            return step(nets, batch, is_source, 1.0, 1.0, True)

    shared, shared_grads = _step_and_grads(nets, run)
    monkeypatch.setattr(algorithms, "adversarial_losses", reference_adversarial_losses)
    reference, reference_grads = _step_and_grads(nets, run)
    for field in ("total", "contrastive", "generator", "discriminator", "bc", "d_accuracy"):
        assert torch.equal(getattr(shared, field), getattr(reference, field)), field
    assert shared_grads.keys() == reference_grads.keys() == dict(nets.named_parameters()).keys()
    for name, grad in shared_grads.items():
        if not autocast:
            assert torch.equal(grad, reference_grads[name]), name
        else:  # D's two gradients add up in float32 here, in bfloat16 at autocast's cached weight cast there
            torch.testing.assert_close(grad, reference_grads[name], rtol=2e-2, atol=1e-4, msg=name)


def test_shared_discriminator_call_without_grad_and_with_a_frozen_discriminator():
    nets = small_nets(use_state=True)
    state, expert = torch.randn(8, 4), torch.randn(8, 2)
    with torch.no_grad():
        agent = nets.generator(nets.encoder(state))
        no_grad = adversarial_losses(nets.discriminator, expert, agent, state)
    want = reference_adversarial_losses(nets.discriminator, expert, agent, state)
    assert all(torch.equal(a, b) for a, b in zip(no_grad, want, strict=True))
    nets.discriminator.requires_grad_(False)
    agent = nets.generator(nets.encoder(state))
    _, loss_g, _ = adversarial_losses(nets.discriminator, expert, agent, state)
    loss_g.backward()
    assert all(p.grad is None for p in nets.discriminator.parameters())
    assert all(p.grad is not None for p in nets.generator.parameters())
