"""A checkpoint's deterministic policy as data (`PolicyGraph`: normaliser, layers, structure), and the JAX policy
the exported C function and ONNX model are held to (`action_fn`)."""

from __future__ import annotations

import hashlib
import json
import pathlib
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from quadsim_jax.agents import checkpoint as checkpoint_lib

FUNCTION = "quadsim_policy"
AXES = 3


class Layer(NamedTuple):
    """One dense layer, `x @ kernel + bias`, then (but the last layer) the activation and, where the network has
    it, flax's layer normalisation (`norm_scale`, `norm_bias`)."""

    kernel: np.ndarray  # (inputs, outputs) float32
    bias: np.ndarray  # (outputs,) float32
    norm_scale: np.ndarray | None = None  # (outputs,) float32
    norm_bias: np.ndarray | None = None  # (outputs,) float32


class PolicyGraph(NamedTuple):
    """A deterministic policy as data: what `to_c` writes."""

    mean: np.ndarray  # (observation_size,) the normaliser's mean (zeros where observations are not normalised)
    std: np.ndarray  # (observation_size,) its std (ones where not normalised)
    layers: tuple[Layer, ...]
    activation: str
    per_axis: bool  # each axis' mean from a row [its angle error, its rate error, one-hot axis]
    odd: bool  # mean(x) = (m(x) - m(-x)) / 2
    anchored: bool  # mean(x) = m(x) - m(0), after `odd`
    squash: str  # "tanh" (a tanh-normal policy's mode) or "clip" (a normal one's, as the env clips it)

    @property
    def obs_size(self) -> int:
        """Length of the observation the policy takes: its normaliser's."""
        return int(self.mean.size)

    @property
    def weights(self) -> int:
        """Float32 numbers stored: the normaliser and every layer."""
        norms = sum(2 * layer.bias.size for layer in self.layers if layer.norm_scale is not None)
        return 2 * self.obs_size + norms + sum(layer.kernel.size + layer.bias.size for layer in self.layers)

    @property
    def multiply_adds(self) -> int:
        """Multiply-adds of one call: the dense layers, per axis where per-axis, per network evaluation."""
        rows = AXES if self.per_axis else 1
        evaluations = (2 if self.odd else 1) * (2 if self.anchored else 1)
        return evaluations * rows * sum(layer.kernel.size for layer in self.layers)

    @property
    def width(self) -> int:
        """The widest layer's outputs (the C function's two scratch rows)."""
        return max([layer.kernel.shape[1] for layer in self.layers] + [layer.kernel.shape[0] for layer in self.layers])


def graph(path: str | pathlib.Path) -> PolicyGraph:
    """The `PolicyGraph` of the checkpoint at `path` (`checkpoint.resolve`'s rules); raises ValueError for one
    without its run config or of a network it cannot export."""
    loaded = checkpoint_lib.load(path)
    if loaded.config is None:
        raise ValueError(f"{checkpoint_lib.resolve(path)} has no {checkpoint_lib.RUN_CONFIG_FILE}: it predates export")
    network = loaded.config.network
    normalizer = loaded.params.normalizer
    if loaded.config.trainer.normalize_observations:
        mean, std = (np.asarray(getattr(normalizer, name), np.float32) for name in ("mean", "std"))
    else:
        size = np.shape(normalizer.mean)[-1]
        mean, std = np.zeros(size, np.float32), np.ones(size, np.float32)
    tree = loaded.params.policy["params"]
    per_axis = network.per_axis_policy
    mlp = tree.get("MLP_0", tree)
    count = sum(name.startswith("hidden_") for name in mlp)
    layers = [(mlp[f"hidden_{i}"], mlp.get(f"LayerNorm_{i}")) for i in range(count)]
    if "Dense_0" in tree:  # brax's PolicyModuleWithStd: the MLP's layers, all activated, then the mean's layer
        layers.append((tree["Dense_0"], None))
    known = {"MLP_0", "Dense_0", "std_logparam"}
    known |= {f"{kind}_{i}" for kind in ("hidden", "LayerNorm") for i in range(count)}
    unknown = sorted({*tree, *mlp} - known)
    if unknown:
        raise ValueError(f"{path}: a policy of layers {unknown} cannot be exported (dense and layer-norm layers only)")
    distribution = getattr(network, "distribution", "tanh_normal")
    return PolicyGraph(
        mean=mean,
        std=std,
        layers=tuple(_layer(dense, norm) for dense, norm in layers),
        activation=network.activation,
        per_axis=per_axis,
        odd=network.odd_policy,
        anchored=network.anchored_policy,
        squash="tanh" if distribution == "tanh_normal" else "clip",
    )


def _layer(dense: dict, norm: dict | None) -> Layer:
    floats = lambda x: np.asarray(x, np.float32)  # noqa: E731
    if norm is None:
        return Layer(floats(dense["kernel"]), floats(dense["bias"]))
    return Layer(floats(dense["kernel"]), floats(dense["bias"]), floats(norm["scale"]), floats(norm["bias"]))


def action_fn(path: str | pathlib.Path):
    """`act(obs) -> action` of the checkpoint at `path`: its deterministic JAX policy on (..., obs) observations, the
    action clipped to [-1, 1] as the env takes it. The reference the exported functions are held to."""
    loaded = checkpoint_lib.load(path)
    infer = checkpoint_lib.make_inference(loaded.algo, loaded.networks, loaded.params, deterministic=True)
    key = jax.random.PRNGKey(0)  # unused: the deterministic policy draws nothing
    return lambda obs: jnp.clip(infer(jnp.asarray(obs, jnp.float32), key)[0], -1.0, 1.0)


def provenance(path: str | pathlib.Path) -> dict[str, Any]:
    """What the exported files name: the checkpoint folder, its algorithm, its run config and the SHA-256 of its
    `checksums.json` (which holds the SHA-256 of every file of the checkpoint)."""
    folder = checkpoint_lib.resolve(path)
    sums = folder / checkpoint_lib.CHECKSUM_FILE
    config = json.loads((folder / checkpoint_lib.RUN_CONFIG_FILE).read_text())
    digest = hashlib.sha256(sums.read_bytes()).hexdigest() if sums.is_file() else "none (no checksums.json)"
    return {"checkpoint": str(folder), "algo": config["algo"], "config": config, "sha256": digest}
