"""The three feed-forward networks of the proposed agent (paper section 4.1, Figure 2).

Plain ``nn.Module``s with no LeRobot dependency. Every network works on padded, normalised
tensors: states padded to the policy's largest state dimension, actions to its largest action
dimension. None of them is ever given the task identity; E must tell tasks apart from the state.

The paper says only "deep feed-forward networks"; the widths (256 x 2 hidden, ReLU) are ours
and configurable.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


def mlp(in_dim: int, out_dim: int, hidden_dim: int, num_hidden_layers: int) -> nn.Sequential:
    """A ReLU MLP: ``num_hidden_layers`` hidden layers of ``hidden_dim`` units, linear output."""
    layers: list[nn.Module] = []
    dim = in_dim
    for _ in range(num_hidden_layers):
        layers += [nn.Linear(dim, hidden_dim), nn.ReLU()]
        dim = hidden_dim
    layers.append(nn.Linear(dim, out_dim))
    return nn.Sequential(*layers)


class TaskEmbeddingNetwork(nn.Module):
    """E (section 4.1.1): maps a state s to the task embedding z = E(s) in R^n."""

    def __init__(self, state_dim: int, embedding_dim: int, hidden_dim: int, num_hidden_layers: int):
        super().__init__()
        self.net = mlp(state_dim, embedding_dim, hidden_dim, num_hidden_layers)

    def forward(self, state: Tensor) -> Tensor:
        return self.net(state)


class ActionGenerator(nn.Module):
    """G (section 4.1.2): maps a task embedding z to an action a = G(z) (normalised, padded)."""

    def __init__(self, embedding_dim: int, action_dim: int, hidden_dim: int, num_hidden_layers: int):
        super().__init__()
        self.net = mlp(embedding_dim, action_dim, hidden_dim, num_hidden_layers)

    def forward(self, z: Tensor) -> Tensor:
        return self.net(z)


class Discriminator(nn.Module):
    """D (section 4.1.2): the logit of the probability that an action is the expert's.

    The paper's D sees the action only (``use_state=False``). With ``use_state=True`` D also sees
    the state, a departure: an action-only D is fooled by any state-independent action
    distribution with the expert's marginal (see ``RepAdaptConfig.discriminator_input``).

    The first layer is split into ``action_in`` and ``state_in`` (their sum equals one linear
    layer on the concatenation) so that either input can be widened independently by zero
    columns when the policy learns a task with larger dimensions.
    """

    def __init__(
        self, action_dim: int, state_dim: int, hidden_dim: int, num_hidden_layers: int, use_state: bool
    ):
        super().__init__()
        if num_hidden_layers < 1:
            raise ValueError(f"the discriminator needs at least one hidden layer, got {num_hidden_layers}")
        self.use_state = use_state
        self.action_in = nn.Linear(action_dim, hidden_dim)
        self.state_in = nn.Linear(state_dim, hidden_dim, bias=False) if use_state else None
        self.body = nn.Sequential(nn.ReLU(), mlp(hidden_dim, 1, hidden_dim, num_hidden_layers - 1))

    def forward(self, action: Tensor, state: Tensor | None = None) -> Tensor:
        h = self.action_in(action)
        if self.state_in is not None:
            if state is None:
                raise ValueError("this discriminator scores (state, action) pairs: pass the state")
            h = h + self.state_in(state)
        return self.body(h).squeeze(-1)


class RepAdaptNetworks(nn.Module):
    """E, G and D together, sized for the policy's largest state and action dimensions."""

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        embedding_dim: int,
        hidden_dim: int,
        num_hidden_layers: int,
        discriminator_uses_state: bool,
    ):
        super().__init__()
        self.encoder = TaskEmbeddingNetwork(state_dim, embedding_dim, hidden_dim, num_hidden_layers)
        self.generator = ActionGenerator(embedding_dim, action_dim, hidden_dim, num_hidden_layers)
        self.discriminator = Discriminator(
            action_dim, state_dim, hidden_dim, num_hidden_layers, discriminator_uses_state
        )

    def act(self, state: Tensor) -> Tensor:
        """a = G(E(s)) for padded, normalised states (the policy at inference)."""
        return self.generator(self.encoder(state))


def pad_state_dict_to(target: dict[str, Tensor], source: dict[str, Tensor]) -> dict[str, Tensor]:
    """Fit ``source`` tensors into ``target``'s shapes by zero padding each dimension at its end.

    Used when a policy that learned small tasks grows for a task with larger dimensions: new input
    columns are zero, so outputs on the old (zero padded) inputs are unchanged, and new output rows
    are zero. Keys missing from ``source`` are left out; a source tensor larger than its target in
    any dimension is an error (the networks never shrink).
    """
    padded: dict[str, Tensor] = {}
    for key, value in source.items():
        if key not in target or target[key].shape == value.shape:
            padded[key] = value
            continue
        want = target[key].shape
        if value.dim() != len(want) or any(s > w for s, w in zip(value.shape, want, strict=True)):
            raise ValueError(
                f"cannot fit checkpoint tensor {key!r} of shape {tuple(value.shape)} into {tuple(want)}: "
                "a repadapt policy can only grow (did hidden_dim, embedding_dim or num_hidden_layers change?)"
            )
        grown = torch.zeros(want, dtype=value.dtype, device=value.device)
        grown[tuple(slice(0, s) for s in value.shape)] = value
        padded[key] = grown
    return padded
