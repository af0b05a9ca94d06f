"""brax PPO, SAC and APG networks with structural options for the policy and for SAC's critic.

- `odd_policy`: `policy(-obs) = -policy(obs)`. The attitude error dynamics are odd (the linear model
  exactly; the nonlinear one's gyroscopic coupling is second order in the rates), so the ideal controller
  is too. An odd policy outputs exactly no torque at zero error, where a plain MLP keeps a learned offset
  (a steady-state error). The action mean is the odd part of the network, `(m(obs) - m(-obs)) / 2`, and
  its noise scale the even part; the normaliser is applied to `obs` and `-obs` alike.
- `per_axis_policy`: each axis' action from that axis' angle and rate errors only, through one MLP shared
  by the three axes (with a one-hot axis input). The linear model's axes are decoupled, so the full MLP's
  cross-axis inputs only add cross-talk (large theta and psi errors pushing phi).
- `per_axis_critic` (SAC only): Q as the sum over the axes of one MLP of that axis' two errors and action (with a
  one-hot axis input). The cost is a sum over the axes and the linear model's axes are decoupled, so the value is
  too; a critic of all nine inputs must learn that separability from data.
- `anchored_policy`: the action mean minus its value at zero error, `m(obs) - m(0)`: no offset either, at
  one extra network row per batch instead of twice the work, but not odd.

The factories keep brax's defaults (all off), so they can stand in for brax's own; `quadsim_jax.agents.configs`'
network configs, the defaults of the library's trainers and of `python -m train`, turn on the first two and SAC's
per-axis critic. `factory_kwargs` gives a factory those settings.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
from flax import linen

from quadsim_jax import _brax_compat
from quadsim_jax.agents.configs import NetworkConfig

# isort: split
from brax.training import distribution as _distribution
from brax.training import networks as _networks
from brax.training import types as _types
from brax.training.agents.apg import networks as _apg_networks
from brax.training.agents.ppo import networks as _ppo_networks
from brax.training.agents.sac import networks as _sac_networks

AXES = 3
APG_OUTPUT_INIT_SCALE = 0.1  # APG's per-axis policy starts near zero torque, as brax APG's orthogonal(0.01) init
make_inference_fn = _ppo_networks.make_inference_fn  # the inference is brax's: only the policy network differs


def _axis_rows(obs: jax.Array, *columns: jax.Array) -> jax.Array:
    """(..., 3, 2 + len(columns) + 3) rows, one per axis: its angle and rate errors, `columns`' entry for that axis
    (each (..., 3)) and a one-hot axis."""
    axis = jnp.broadcast_to(jnp.eye(AXES, dtype=obs.dtype), obs.shape[:-1] + (AXES, AXES))
    return jnp.concatenate([jnp.stack([obs[..., 0::2], obs[..., 1::2], *columns], axis=-1), axis], axis=-1)


class PerAxisMLP(linen.Module):
    """(..., 6) errors [e_phi, e_phidot, ...] -> each axis' action parameters from its own two errors.

    tanh_normal: (..., 2 * 3) [loc per axis, scale per axis]. normal: ((..., 3) loc, (..., 3) std) with a
    state-independent std, as brax's `PolicyModuleWithStd` with `noise_std_type="log"`.
    """

    hidden_layer_sizes: Sequence[int]
    activation: Any
    kernel_init: Any
    distribution_type: str = "tanh_normal"
    init_noise_std: float = 1.0

    @linen.compact
    def __call__(self, obs: jax.Array):
        outputs = 2 if self.distribution_type == "tanh_normal" else 1
        mlp = _networks.MLP(
            layer_sizes=list(self.hidden_layer_sizes) + [outputs],
            activation=self.activation,
            kernel_init=self.kernel_init,
        )
        out = mlp(_axis_rows(obs))  # (..., 3, outputs)
        if self.distribution_type == "tanh_normal":
            return jnp.concatenate([out[..., 0], out[..., 1]], axis=-1)
        std = _networks.LogParam(self.init_noise_std, size=AXES, name="std_logparam")()
        return out[..., 0], jnp.broadcast_to(std, out.shape[:-1])


class PerAxisQ(linen.Module):
    """(..., 6) errors and (..., 3) actions -> (..., n_critics) values, each the sum over the axes of one MLP of
    that axis' angle error, rate error and action (with a one-hot axis input)."""

    hidden_layer_sizes: Sequence[int]
    activation: Any
    kernel_init: Any
    n_critics: int = 2
    layer_norm: bool = False

    @linen.compact
    def __call__(self, obs: jax.Array, actions: jax.Array):
        inputs = _axis_rows(obs, actions)
        layers = list(self.hidden_layer_sizes) + [1]
        critics = [
            _networks.MLP(layers, self.activation, self.kernel_init, layer_norm=self.layer_norm)(inputs)
            for _ in range(self.n_critics)
        ]
        return jnp.sum(jnp.concatenate(critics, axis=-1), axis=-2)  # (..., 3, n_critics) summed over the axes


def factory_kwargs(config: NetworkConfig) -> dict[str, Any]:
    """The factory's keyword arguments of a network config, the activation as brax's function."""
    kwargs = config.factory_kwargs()
    return {**kwargs, "activation": _networks.ACTIVATION[kwargs["activation"]]}


def make_ppo_networks(
    observation_size: int,
    action_size: int,
    odd_policy: bool = False,
    per_axis_policy: bool = False,
    anchored_policy: bool = False,
    output_init_scale: float = 1.0,
    min_std: float | None = None,
    **kwargs: Any,
):
    """brax's `make_ppo_networks`, with the policy made odd and/or per-axis as asked, its output layer's initial
    weights multiplied by `output_init_scale` and, if given, its tanh-normal's std floored at `min_std`."""
    base = _ppo_networks.make_ppo_networks(observation_size, action_size, **kwargs)
    normal = kwargs.get("distribution_type", "tanh_normal") == "normal"
    if min_std is not None:
        if normal:
            raise ValueError("min_std floors the tanh_normal distribution's std; distribution_type is 'normal'")
        floored = _distribution.NormalTanhDistribution(event_size=action_size, min_std=min_std)
        base = base.replace(parametric_action_distribution=floored)
    if per_axis_policy and normal and kwargs.get("noise_std_type") != "log":
        raise ValueError("per_axis_policy with distribution_type 'normal' needs noise_std_type 'log'")
    policy = base.policy_network
    if not per_axis_policy:
        policy = _networks.FeedForwardNetwork(
            init=lambda key: _scale_output_layer(base.policy_network.init(key), output_init_scale),
            apply=policy.apply,
        )
    policy = _structured(
        policy,
        observation_size,
        action_size,
        odd_policy,
        per_axis_policy,
        anchored_policy,
        output_init_scale=output_init_scale,
        **kwargs,
    )
    return base.replace(policy_network=policy)


def make_sac_networks(
    observation_size: int,
    action_size: int,
    odd_policy: bool = False,
    per_axis_policy: bool = False,
    anchored_policy: bool = False,
    per_axis_critic: bool = False,
    critic_activation: str | None = None,
    **kwargs: Any,
):
    """brax's `make_sac_networks`, with the policy made odd, per-axis and/or anchored, the critic per-axis and its
    activation (by name; None: the policy's) as asked."""
    base = _sac_networks.make_sac_networks(observation_size, action_size, **kwargs)
    flags = odd_policy, per_axis_policy, anchored_policy
    base = _replace_policy(base, observation_size, action_size, flags, kwargs, (256, 256), linen.relu)
    critic_kwargs = {**kwargs, "activation": _networks.ACTIVATION[critic_activation]} if critic_activation else kwargs
    if per_axis_critic:
        _check_axes("per_axis_critic", observation_size, action_size)
        base = base.replace(q_network=_per_axis_q_network(_flat_size(observation_size), action_size, **critic_kwargs))
    elif critic_activation:
        base = base.replace(
            q_network=_sac_networks.make_sac_networks(observation_size, action_size, **critic_kwargs).q_network
        )
    return base


def make_apg_networks(
    observation_size: int,
    action_size: int,
    odd_policy: bool = False,
    per_axis_policy: bool = False,
    anchored_policy: bool = False,
    **kwargs: Any,
):
    """brax's `make_apg_networks`, with the policy made odd, per-axis and/or anchored as asked."""
    base = _apg_networks.make_apg_networks(observation_size, action_size, **kwargs)
    flags = odd_policy, per_axis_policy, anchored_policy
    init = {"output_init_scale": APG_OUTPUT_INIT_SCALE}
    return _replace_policy(base, observation_size, action_size, flags, kwargs, (32,) * 4, linen.elu, init)


def _replace_policy(
    base, observation_size, action_size, flags, kwargs, hidden_default, activation_default, init: dict | None = None
):
    """`base` with its policy structured by `flags`; the per-axis MLP takes the factory's (or its default) hidden
    sizes, activation and observation preprocessor."""
    policy = _structured(
        base.policy_network,
        observation_size,
        action_size,
        *flags,
        preprocess_observations_fn=kwargs.get("preprocess_observations_fn", _types.identity_observation_preprocessor),
        policy_hidden_layer_sizes=kwargs.get("hidden_layer_sizes", hidden_default),
        activation=kwargs.get("activation", activation_default),
        **(init or {}),
    )
    return base.replace(policy_network=policy)


def _structured(policy, observation_size, action_size, odd, per_axis, anchored, **per_axis_kwargs):
    if per_axis:
        _check_axes("per_axis_policy", observation_size, action_size)
        policy = _per_axis_policy(_flat_size(observation_size), **per_axis_kwargs)
    if odd:
        policy = _odd(policy, action_size)
    if anchored:
        policy = _anchored(policy, action_size, _flat_size(observation_size))
    return policy


def _check_axes(option: str, observation_size, action_size: int) -> None:
    if action_size != AXES or _flat_size(observation_size) != 2 * AXES:
        raise ValueError(f"{option} needs 6 observations and 3 actions; got {observation_size}, {action_size}")


def _flat_size(observation_size) -> int:
    return int(observation_size[-1]) if isinstance(observation_size, (tuple, list)) else int(observation_size)


def _per_axis_policy(
    observation_size: int,
    preprocess_observations_fn=_types.identity_observation_preprocessor,
    policy_hidden_layer_sizes: Sequence[int] = (32,) * 4,
    activation=linen.swish,
    policy_network_kernel_init_fn=jax.nn.initializers.lecun_uniform,
    policy_network_kernel_init_kwargs=None,
    distribution_type: str = "tanh_normal",
    init_noise_std: float = 1.0,
    output_init_scale: float = 1.0,
    **_: Any,
):
    module = PerAxisMLP(
        hidden_layer_sizes=tuple(policy_hidden_layer_sizes),
        activation=activation,
        kernel_init=policy_network_kernel_init_fn(**(policy_network_kernel_init_kwargs or {})),
        distribution_type=distribution_type,
        init_noise_std=init_noise_std,
    )

    def apply(processor_params, policy_params, obs):
        return module.apply(policy_params, preprocess_observations_fn(obs, processor_params))

    return _networks.FeedForwardNetwork(
        init=lambda key: _scale_output_layer(module.init(key, jnp.zeros((1, observation_size))), output_init_scale),
        apply=apply,
    )


def _per_axis_q_network(
    observation_size: int,
    action_size: int,
    preprocess_observations_fn=_types.identity_observation_preprocessor,
    hidden_layer_sizes: Sequence[int] = (256, 256),
    activation=linen.relu,
    q_network_kernel_init_fn=jax.nn.initializers.lecun_uniform,
    q_network_kernel_init_kwargs=None,
    q_network_layer_norm: bool = False,
    **_: Any,
):
    module = PerAxisQ(
        hidden_layer_sizes=tuple(hidden_layer_sizes),
        activation=activation,
        kernel_init=q_network_kernel_init_fn(**(q_network_kernel_init_kwargs or {})),
        layer_norm=q_network_layer_norm,
    )

    def apply(processor_params, q_params, obs, actions):
        return module.apply(q_params, preprocess_observations_fn(obs, processor_params), actions)

    dummy_obs, dummy_action = jnp.zeros((1, observation_size)), jnp.zeros((1, action_size))
    return _networks.FeedForwardNetwork(init=lambda key: module.init(key, dummy_obs, dummy_action), apply=apply)


def _scale_output_layer(params, scale: float):
    """`params` of a `PerAxisMLP` or of brax's `MLP` with its output layer's kernel multiplied by `scale`."""
    if scale == 1.0:
        return params
    nested = "MLP_0" in params["params"]
    layers = params["params"]["MLP_0"] if nested else params["params"]
    last = f"hidden_{sum(name.startswith('hidden_') for name in layers) - 1}"
    scaled = {**layers, last: {**layers[last], "kernel": layers[last]["kernel"] * scale}}
    return {**params, "params": {**params["params"], "MLP_0": scaled} if nested else scaled}


def _odd(policy, action_size: int):
    def apply(processor_params, policy_params, obs):
        plus = policy.apply(processor_params, policy_params, obs)
        minus = policy.apply(processor_params, policy_params, -obs)
        if isinstance(plus, tuple):  # normal: (loc, std)
            return (plus[0] - minus[0]) / 2, (plus[1] + minus[1]) / 2
        loc = (plus[..., :action_size] - minus[..., :action_size]) / 2
        scale = (plus[..., action_size:] + minus[..., action_size:]) / 2
        return jnp.concatenate([loc, scale], axis=-1)

    return _networks.FeedForwardNetwork(init=policy.init, apply=apply)


def _anchored(policy, action_size: int, observation_size: int):
    def apply(processor_params, policy_params, obs):
        out = policy.apply(processor_params, policy_params, obs)
        at_zero = policy.apply(processor_params, policy_params, jnp.zeros((1, observation_size), obs.dtype))
        if isinstance(out, tuple):
            return out[0] - at_zero[0][0], out[1]
        return jnp.concatenate([out[..., :action_size] - at_zero[0, :action_size], out[..., action_size:]], axis=-1)

    return _networks.FeedForwardNetwork(init=policy.init, apply=apply)


for _factory, _base, _extra in (
    (make_ppo_networks, _ppo_networks.make_ppo_networks, {"output_init_scale": 1.0, "min_std": None}),
    (make_sac_networks, _sac_networks.make_sac_networks, {"per_axis_critic": False, "critic_activation": None}),
    (make_apg_networks, _apg_networks.make_apg_networks, {}),
):
    _brax_compat.with_keyword_signature(
        _factory, _base, odd_policy=False, per_axis_policy=False, anchored_policy=False, **_extra
    )
