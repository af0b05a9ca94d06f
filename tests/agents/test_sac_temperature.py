"""SAC's temperature loss against the tanh-Gaussian's entropy computed with numpy quadrature."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training import distribution, networks, types
from brax.training.agents.sac.networks import SACNetworks

from quadsim_jax.agents import sac

LOC = np.array([0.3, -1.2, 0.0])
STD = np.array([0.05, 0.4, 1.0])
BATCH = 200_000


def _tanh_normal_entropy(loc: np.ndarray, std: np.ndarray) -> float:
    """Entropy of tanh(z), z ~ N(loc, std^2) per dimension: the Gaussian's plus E[log(1 - tanh(z)^2)]."""
    nodes, weights = np.polynomial.hermite_e.hermegauss(200)
    z = loc[:, None] + std[:, None] * nodes
    log_sech_squared = np.log(4.0) - 2.0 * np.logaddexp(z, -z)  # log(1 - tanh(z)^2) without its underflow
    jacobian = (weights * log_sech_squared).sum(axis=1) / np.sqrt(2 * np.pi)
    return float((0.5 * np.log(2 * np.pi * np.e * std**2) + jacobian).sum())


def _network():
    """A policy whose every observation gets the tanh-Gaussian N(LOC, STD^2) (brax's softplus scale + 0.001)."""
    raw_scale = np.log(np.expm1(STD - 0.001))
    params = jnp.asarray(np.concatenate([LOC, raw_scale]), jnp.float32)
    policy = networks.FeedForwardNetwork(
        init=lambda key: None, apply=lambda _norm, _params, obs: jnp.broadcast_to(params, obs.shape[:-1] + (6,))
    )
    return SACNetworks(
        policy_network=policy, q_network=policy, parametric_action_distribution=distribution.NormalTanhDistribution(3)
    )


def _loss(target_entropy: float, log_alpha: float) -> float:
    transitions = types.Transition(
        observation=jnp.zeros((BATCH, 6)), action=None, reward=None, discount=None, next_observation=None
    )
    loss = sac.temperature_loss(_network(), target_entropy)
    return float(loss(jnp.float32(log_alpha), None, None, transitions, jax.random.PRNGKey(0)))


@pytest.mark.parametrize("target_entropy", [-1.5, -6.0, 2.0])
def test_temperature_loss_is_alpha_times_entropy_minus_its_target(target_entropy):
    entropy = _tanh_normal_entropy(LOC, STD)
    expected = np.exp(0.4) * (entropy - target_entropy)
    assert _loss(target_entropy, 0.4) == pytest.approx(expected, abs=0.01 * np.exp(0.4))


def test_temperature_grows_when_the_entropy_is_below_its_target():
    entropy = _tanh_normal_entropy(LOC, STD)
    grad = lambda target: jax.grad(  # noqa: E731
        lambda la: sac.temperature_loss(_network(), target)(
            la, None, None, types.Transition(jnp.zeros((4096, 6)), None, None, None, None), jax.random.PRNGKey(1)
        )
    )(jnp.float32(0.0))
    assert grad(entropy + 1.0) < 0 < grad(entropy - 1.0)  # gradient descent raises log alpha below the target
