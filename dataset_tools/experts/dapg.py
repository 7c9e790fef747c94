"""The DAPG experts of Adroit Door and Hammer (Rajeswaran et al., RSS 2018).

The weights come from the public repository ``aravindr93/hand_dapg`` (``dapg/policies/``,
``door-v0.pickle`` and ``hammer-v0.pickle``), or as the same numbers in ``.npz`` form. A pickle
can run code, and these name classes (``mjrl``, old torch paths) that no longer exist, so they
are read with :class:`RestrictedUnpickler`: it admits only the globals this format needs, maps
the obsolete classes to inert stand-ins, and refuses everything else before it is called.
"""

from __future__ import annotations

import io
import os
import pickle
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dataset_tools.experts.base import Expert

# torch is imported only to read the original pickles: a DapgExpert is numpy only, so evaluation
# workers can unpickle one without importing torch.

EXPERT_DIR_ENV = "REPADAPT_EXPERT_DIR"
SOURCE_HINT = (
    "download it from the public repository aravindr93/hand_dapg (dapg/policies/{file}) "
    f"and pass --expert_path=FILE, or set {EXPERT_DIR_ENV} to its directory"
)


class _Inert:
    """Stand-in for a pickled object: keeps its state, has no behaviour."""

    def __init__(self, *args, **kwargs):
        pass

    def __setstate__(self, state):
        self.__dict__.update(state if isinstance(state, dict) else {"state": state})


class _TorchFunctions:
    """Stand-in for ``torch._C._VariableFunctions``: only names the nonlinearity it is asked for."""

    allowed = frozenset({"tanh", "relu"})


def _restricted_getattr(obj, name: str):
    if obj is _TorchFunctions and name in _TorchFunctions.allowed:
        return name
    raise pickle.UnpicklingError(f"refused getattr({obj!r}, {name!r}) while reading an expert pickle")


def _load_storage_from_bytes(data: bytes):
    import torch

    return torch.load(io.BytesIO(data), weights_only=True)


def _rebuild_tensor_v2(*args):
    import torch

    return torch._utils._rebuild_tensor_v2(*args)


def _rebuild_parameter(*args):
    import torch

    return torch._utils._rebuild_parameter(*args)


def _placeholder(*args, **kwargs):
    return None


def _inert_class(name: str) -> type:
    return type(name, (_Inert,), {})


_ALLOWED = {
    ("mjrl.policies.gaussian_mlp", "MLP"): _inert_class("MLP"),
    ("mjrl.utils.fc_network", "FCNetwork"): _inert_class("FCNetwork"),
    ("torch.nn.modules.linear", "Linear"): _inert_class("Linear"),
    ("torch.nn.modules.container", "ModuleList"): _inert_class("ModuleList"),
    ("torch.nn.backends.thnn", "_get_thnn_function_backend"): _placeholder,
    ("torch._C", "_VariableFunctions"): _TorchFunctions,
    ("builtins", "getattr"): _restricted_getattr,
    ("torch.storage", "_load_from_bytes"): _load_storage_from_bytes,
    ("torch._utils", "_rebuild_tensor_v2"): _rebuild_tensor_v2,
    ("torch._utils", "_rebuild_parameter"): _rebuild_parameter,
    ("collections", "OrderedDict"): __import__("collections").OrderedDict,
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    ("numpy.core.multiarray", "_reconstruct"): np._core.multiarray._reconstruct,
    ("numpy.core.multiarray", "scalar"): np._core.multiarray.scalar,
    ("numpy._core.multiarray", "_reconstruct"): np._core.multiarray._reconstruct,
    ("numpy._core.multiarray", "scalar"): np._core.multiarray.scalar,
}


class RestrictedUnpickler(pickle.Unpickler):
    """An unpickler that resolves only the globals of the hand_dapg policy format."""

    def find_class(self, module: str, name: str):
        try:
            return _ALLOWED[(module, name)]
        except KeyError:
            raise pickle.UnpicklingError(
                f"refused to load {module}.{name}: not part of the hand_dapg policy format"
            ) from None


@dataclass
class DapgWeights:
    """The Gaussian MLP policy: two tanh layers of 32 units, affine in/out maps, log std."""

    w0: np.ndarray
    b0: np.ndarray
    w1: np.ndarray
    b1: np.ndarray
    w2: np.ndarray
    b2: np.ndarray
    in_shift: np.ndarray
    in_scale: np.ndarray
    out_shift: np.ndarray
    out_scale: np.ndarray
    log_std: np.ndarray


def _as_numpy(value) -> np.ndarray:
    if type(value).__module__.startswith("torch"):  # a tensor or parameter of the pickle
        return value.detach().cpu().numpy().astype(np.float64)
    return np.asarray(value, dtype=np.float64)


def _weights_from_pickle(path: Path) -> DapgWeights:
    with path.open("rb") as f:
        policy = RestrictedUnpickler(f).load()
    try:
        model = policy.model
        layers = model._modules["fc_layers"]._modules
        params = [layers[key]._parameters for key in sorted(layers, key=int)]
        arrays = {}
        for i, p in enumerate(params):
            arrays[f"w{i}"], arrays[f"b{i}"] = _as_numpy(p["weight"]), _as_numpy(p["bias"])
        for key in ("in_shift", "in_scale", "out_shift", "out_scale"):
            arrays[key] = _as_numpy(model.__dict__[key])
        arrays["log_std"] = _as_numpy(policy.log_std)
    except (AttributeError, KeyError, ValueError) as err:
        raise ValueError(f"{path} does not hold a hand_dapg Gaussian MLP policy ({err!r})") from err
    return DapgWeights(**arrays)


def load_dapg_weights(path: str | os.PathLike) -> DapgWeights:
    """Read a hand_dapg policy from its original ``.pickle`` or from the ``.npz`` of its arrays."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"expert file {path} does not exist; " + SOURCE_HINT.format(file=path.name))
    try:
        if path.suffix == ".npz":
            with np.load(path) as data:
                return DapgWeights(
                    **{k: data[k].astype(np.float64) for k in DapgWeights.__dataclass_fields__}
                )
        return _weights_from_pickle(path)
    except pickle.UnpicklingError as err:
        raise pickle.UnpicklingError(f"cannot read expert file {path}: {err}") from err
    except (OSError, EOFError, pickle.PickleError, KeyError, TypeError, ValueError) as err:
        raise ValueError(f"cannot read expert file {path}: {err}") from err


class DapgExpert(Expert):
    """The DAPG network of ``../shared/experts/README.md``; noise is exp(log_std) * N(0, 1) scaled by
    ``noise_std`` (``noise_std=1`` is the policy's own stochastic expert)."""

    def __init__(self, weights: DapgWeights, action_low, action_high, noise_std: float = 0.0, seed=None):
        super().__init__(action_low, action_high, 0.0, seed)
        self.weights = weights
        self.policy_noise = float(noise_std)

    def mean_action(self, obs: np.ndarray) -> np.ndarray:
        w = self.weights
        x = (obs - w.in_shift) / (w.in_scale + 1e-8)
        h = np.tanh(x @ w.w0.T + w.b0)
        h = np.tanh(h @ w.w1.T + w.b1)
        action = (h @ w.w2.T + w.b2) * w.out_scale + w.out_shift
        if self.policy_noise > 0:
            action = action + np.exp(w.log_std) * self.policy_noise * self.rng.normal(size=action.shape)
        return action
