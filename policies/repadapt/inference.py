"""The repadapt policy at inference in plain numpy: ``select_action`` and ``embed`` without torch.

:class:`RepAdaptInference` holds copies (float32) of E's and G's weights and of each task's
normalisation tables, and computes a = G(E(s)) with the same operations, in the same order, as
:meth:`RepAdaptPolicy.select_action <.modeling_repadapt.RepAdaptPolicy.select_action>`:
``clip((s - mean) / std, ±state_clip) * mask`` on the state padded or cut to the policy's width
(the tables of ``_register_task_tables``, std floor included), the two ReLU MLPs,
then ``(a * std + mean) * mask`` cut to the task's own action size. The elementwise steps round
exactly as torch's do; the matrix products may sum in another order (BLAS), so actions agree to
float32 rounding, not bit for bit.

Evaluation calls a small network once per simulator step: torch's per-operation dispatch (about
5 µs an op) and LeRobot's processor pipelines cost several times the arithmetic there, and this
copy needs neither, so it also runs in worker processes that never import torch. It is picklable
(numpy arrays only).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class UnsupportedNetwork(ValueError):
    """The policy's E or G is not a plain Linear/ReLU stack: use its own ``select_action``."""


def _layers(sequential) -> list[tuple[np.ndarray, np.ndarray] | str]:
    """A ``torch.nn.Sequential`` of Linear and ReLU as [(W^T, b) | "relu", ...] in float32."""
    from torch import nn

    layers: list[tuple[np.ndarray, np.ndarray] | str] = []
    for module in sequential:
        if isinstance(module, nn.Linear) and module.bias is not None:
            weight = module.weight.detach().to("cpu", copy=True).float().numpy()
            bias = module.bias.detach().to("cpu", copy=True).float().numpy()
            layers.append((np.ascontiguousarray(weight.T), bias))
        elif isinstance(module, nn.ReLU):
            layers.append("relu")
        else:
            raise UnsupportedNetwork(f"no numpy inference for a {type(module).__name__} layer")
    return layers


def _run(layers: Sequence[tuple[np.ndarray, np.ndarray] | str], x: np.ndarray) -> np.ndarray:
    for layer in layers:
        if isinstance(layer, str):
            np.maximum(x, np.float32(0.0), out=x)
        else:
            weight, bias = layer
            x = x @ weight  # a new array: the caller's input is never written
            x += bias
    return x


class RepAdaptInference:
    """a = G(E(s)) and z = E(s) of a :class:`~.modeling_repadapt.RepAdaptPolicy`, in numpy.

    Build it with :meth:`from_policy`; later changes to the policy's weights are not seen.
    """

    def __init__(
        self,
        encoder,
        generator,
        tasks: dict[str, dict[str, np.ndarray | int]],
        state_width: int,
        state_clip: float,
    ):
        self.encoder = encoder
        self.generator = generator
        self.tasks = tasks
        self.state_width = state_width
        self.state_clip = float(state_clip)

    @classmethod
    def from_policy(cls, policy) -> RepAdaptInference:
        """Copy the weights and per-task tables of ``policy`` (raises :class:`UnsupportedNetwork`)."""
        acting_encoder, acting_generator = policy.acting_networks()
        encoder, generator = _layers(acting_encoder.net), _layers(acting_generator.net)

        def table(name: str) -> np.ndarray:
            return getattr(policy, name).detach().to("cpu").float().numpy()

        state_mean, state_std, state_mask = table("state_mean"), table("state_std"), table("state_mask")
        action_mean, action_std, action_mask = table("action_mean"), table("action_std"), table("action_mask")
        tasks = {}
        for i, spec in enumerate(policy.config.tasks):
            tasks[spec.name] = {
                "state_mean": state_mean[i].copy(),
                "state_std": state_std[i].copy(),
                "state_mask": state_mask[i].copy(),
                "action_mean": action_mean[i].copy(),
                "action_std": action_std[i].copy(),
                "action_mask": action_mask[i].copy(),
                "state_dim": int(spec.state_dim),
                "action_dim": int(spec.action_dim),
                "state_full": bool((state_mask[i] == 1).all()),
                "action_full": bool((action_mask[i] == 1).all()),
            }
        config = policy.config
        return cls(encoder, generator, tasks, int(config.max_state_dim), float(config.state_clip))

    def _task(self, task: str) -> dict:
        try:
            return self.tasks[task]
        except KeyError:
            raise ValueError(f"task {task!r} is not one this policy knows: {list(self.tasks)}") from None

    def normalize_state(self, states: np.ndarray, task: str) -> np.ndarray:
        """Raw (B, >=S_task) states -> normalised (B, S) float32, as ``normalize_state``."""
        t = self._task(task)
        x = np.asarray(states, dtype=np.float32)
        x = x.reshape(len(x), -1)
        if x.shape[-1] < t["state_dim"]:
            raise ValueError(f"the batch's states have {x.shape[-1]} dims, its tasks need {t['state_dim']}")
        width = self.state_width
        if x.shape[-1] >= width:
            x = x[:, :width]
        else:
            x = np.concatenate([x, np.zeros((len(x), width - x.shape[-1]), dtype=np.float32)], axis=1)
        clip = self.state_clip
        y = x - t["state_mean"]  # a new array; then in place, the same float32 roundings as torch's
        np.divide(y, t["state_std"], out=y)
        np.maximum(y, -clip, out=y)  # clamp(-clip, clip), NaN kept as torch keeps it
        np.minimum(y, clip, out=y)
        if not t["state_full"]:  # x * 1 == x exactly: only padded columns need the mask
            np.multiply(y, t["state_mask"], out=y)
        return y

    def embed(self, states: np.ndarray, task: str) -> np.ndarray:
        """(B, D) raw states of ``task`` -> (B, Z) task embeddings z = E(s)."""
        return _run(self.encoder, self.normalize_state(states, task))

    def act(self, states: np.ndarray, task: str) -> np.ndarray:
        """(B, D) raw states of ``task`` -> (B, A_task) float32 raw actions G(E(s))."""
        t = self._task(task)
        action = _run(self.generator, self.embed(states, task))
        raw = action * t["action_std"]
        raw += t["action_mean"]
        if not t["action_full"]:
            np.multiply(raw, t["action_mask"], out=raw)
        return raw[:, : t["action_dim"]]


class TaskActor:
    """``act(states)`` of one task: what a worker process runs for its envs (picklable)."""

    def __init__(self, inference: RepAdaptInference, task: str):
        inference._task(task)  # an unknown task fails here, not in a worker
        self.inference = inference
        self.task = task

    def act(self, states: np.ndarray) -> np.ndarray:
        return self.inference.act(states, self.task)
