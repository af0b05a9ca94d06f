"""The policies' structural options (PPO, SAC, APG): odd in the observation, per axis, saved and loaded with them."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.acme import running_statistics, specs  # noqa: E402

from quadsim_jax.agents import checkpoint, networks
from quadsim_jax.agents.checkpoint import AgentParams
from quadsim_jax.agents.configs import PPONetworkConfig, RunConfig

SMALL = {"policy_hidden_layer_sizes": (16, 16), "value_hidden_layer_sizes": (8,)}
OPTIONS = [
    {"odd_policy": True},
    {"per_axis_policy": True},
    {"odd_policy": True, "per_axis_policy": True},
    {
        "odd_policy": True,
        "per_axis_policy": True,
        "distribution_type": "normal",
        "noise_std_type": "log",
        "init_noise_std": 0.3,
    },
]


def _policy(options, key=None):
    """A random policy and a normaliser fitted to data with a nonzero mean (so the symmetry must survive it)."""
    key = jax.random.PRNGKey(0) if key is None else key
    nets = networks.make_ppo_networks(6, 3, preprocess_observations_fn=running_statistics.normalize, **SMALL, **options)
    normaliser = running_statistics.init_state(specs.Array((6,), jnp.dtype("float32")))
    normaliser = running_statistics.update(normaliser, 0.7 + 2.0 * jax.random.normal(key, (512, 6)))
    params = nets.policy_network.init(jax.random.fold_in(key, 1))
    return lambda obs: nets.policy_network.apply(normaliser, params, obs)


def _loc(out):
    return np.asarray(out[0] if isinstance(out, tuple) else out[..., :3])


def _scale(out):
    return np.asarray(out[1] if isinstance(out, tuple) else out[..., 3:])


@pytest.mark.parametrize("options", [o for o in OPTIONS if o.get("odd_policy")], ids=str)
def test_odd_policy_negates_its_mean_and_keeps_its_noise_under_a_negated_observation(options):
    apply = _policy(options)
    obs = 3.0 * jax.random.normal(jax.random.PRNGKey(2), (64, 6))
    plus, minus = apply(obs), apply(-obs)
    np.testing.assert_allclose(_loc(minus), -_loc(plus), atol=1e-6)
    np.testing.assert_allclose(_scale(minus), _scale(plus), atol=1e-6)
    assert np.abs(_loc(plus)).max() > 1e-3  # not trivially zero
    np.testing.assert_allclose(_loc(apply(jnp.zeros((1, 6)))), 0.0, atol=1e-7)


def test_a_plain_policy_is_not_odd():
    apply = _policy({})
    obs = jax.random.normal(jax.random.PRNGKey(2), (64, 6))
    assert np.abs(_loc(apply(-obs)) + _loc(apply(obs))).max() > 1e-2


@pytest.mark.parametrize("options", [o for o in OPTIONS if o.get("per_axis_policy")], ids=str)
def test_per_axis_policy_acts_on_each_axis_from_its_own_errors_only(options):
    apply = _policy(options)
    obs = jax.random.normal(jax.random.PRNGKey(3), (32, 6))
    base = _loc(apply(obs))
    for axis in range(3):
        moved = obs.at[:, 2 * axis].add(1.5).at[:, 2 * axis + 1].add(-2.0)
        changed = _loc(apply(moved))
        others = [i for i in range(3) if i != axis]
        np.testing.assert_allclose(changed[:, others], base[:, others], atol=1e-6)
        assert np.abs(changed[:, axis] - base[:, axis]).max() > 1e-3
    # One MLP shared by the axes, told apart by a one-hot axis input: equal errors, different actions.
    same = _loc(apply(jnp.tile(obs[:, :2], (1, 3))))
    assert np.abs(same[:, 0] - same[:, 1]).max() > 1e-4


def test_anchored_policy_gives_no_torque_at_zero_error_without_being_odd():
    apply = _policy({"anchored_policy": True, "per_axis_policy": True})
    np.testing.assert_allclose(_loc(apply(jnp.zeros((1, 6)))), 0.0, atol=1e-7)
    obs = jax.random.normal(jax.random.PRNGKey(2), (64, 6))
    assert np.abs(_loc(apply(-obs)) + _loc(apply(obs))).max() > 1e-3


@pytest.mark.parametrize("per_axis", [True, False], ids=["per_axis", "brax_mlp"])
def test_output_init_scale_shrinks_the_initial_mean_action_and_nothing_else(per_axis):
    obs = 3.0 * jax.random.normal(jax.random.PRNGKey(2), (256, 6))
    outs = {}
    for scale in (1.0, 0.01):
        nets = networks.make_ppo_networks(6, 3, per_axis_policy=per_axis, output_init_scale=scale, **SMALL)
        params = nets.policy_network.init(jax.random.PRNGKey(1))
        outs[scale] = np.asarray(nets.policy_network.apply(None, params, obs))
    # The output layer's bias starts at zero, so its kernel scaled by s scales every output (loc and scale) by s.
    np.testing.assert_allclose(outs[0.01], 0.01 * outs[1.0], rtol=1e-5, atol=1e-7)
    assert np.abs(outs[1.0][:, :3]).mean() > 0.3  # the plain init acts


def test_min_std_floors_the_policy_std_and_leaves_the_mean_action():
    obs = 3.0 * jax.random.normal(jax.random.PRNGKey(2), (256, 6))
    plain = networks.make_ppo_networks(6, 3, per_axis_policy=True, **SMALL)
    floored = networks.make_ppo_networks(6, 3, per_axis_policy=True, min_std=0.2, **SMALL)
    params = plain.policy_network.init(jax.random.PRNGKey(1))
    raw = np.asarray(plain.policy_network.apply(None, params, obs), np.float64)
    raw[:, 3:] -= 30.0  # scale logits far below zero, where only the floor is left
    for nets, floor in ((plain, 1e-3), (floored, 0.2)):
        dist = nets.parametric_action_distribution.create_dist(jnp.asarray(raw, jnp.float32))
        np.testing.assert_allclose(dist.scale, np.log1p(np.exp(raw[:, 3:])) + floor, rtol=1e-6, atol=1e-9)
        mode = nets.parametric_action_distribution.mode(jnp.asarray(raw, jnp.float32))
        np.testing.assert_allclose(mode, np.tanh(raw[:, :3]), rtol=1e-6, atol=1e-7)
    with pytest.raises(ValueError, match="min_std floors the tanh_normal"):
        networks.make_ppo_networks(6, 3, min_std=0.2, distribution_type="normal")
    # The config's floor goes to the tanh-normal only: the normal distribution's learned log-std has none.
    assert networks.factory_kwargs(PPONetworkConfig(policy_min_std=0.2))["min_std"] == 0.2
    assert "min_std" not in networks.factory_kwargs(PPONetworkConfig(policy_min_std=0.2, distribution="normal"))


def test_invalid_per_axis_settings_raise():
    with pytest.raises(ValueError, match="6 observations and 3 actions"):
        networks.make_ppo_networks(8, 3, per_axis_policy=True)
    with pytest.raises(ValueError, match="noise_std_type 'log'"):
        networks.make_ppo_networks(6, 3, per_axis_policy=True, distribution_type="normal")


def test_checkpoint_round_trip_keeps_the_structural_options(tmp_path):
    config = RunConfig.default("ppo").replace(network={**SMALL, "policy_min_std": 0.2})  # odd and per axis
    nets = checkpoint.network_factory("ppo", **networks.factory_kwargs(config.network))(
        6, 3, preprocess_observations_fn=running_statistics.normalize
    )
    normaliser = running_statistics.init_state(specs.Array((6,), jnp.dtype("float32")))
    normaliser = running_statistics.update(normaliser, 0.5 + jax.random.normal(jax.random.PRNGKey(4), (256, 6)))
    params = AgentParams(
        normaliser,
        nets.policy_network.init(jax.random.PRNGKey(5)),
        nets.value_network.init(jax.random.PRNGKey(6)),
    )
    folder = checkpoint.save(tmp_path, 7, params, config)
    saved = checkpoint.load_config(folder)["network_factory_kwargs"]
    assert saved["per_axis_policy"] is True and saved["min_std"] == 0.2
    far_below = jnp.full((1, 6), -30.0)  # raw scale logits where only the std's floor is left
    scale = checkpoint.load(folder).networks.parametric_action_distribution.create_dist(far_below).scale
    np.testing.assert_allclose(scale, 0.2, rtol=1e-6)
    policy = checkpoint.load_policy(folder)
    obs = jax.random.normal(jax.random.PRNGKey(7), (16, 6))
    act = jax.vmap(lambda o: policy.apply(policy.init(jax.random.PRNGKey(0)), o)[0])
    expected = np.tanh(_loc(nets.policy_network.apply(normaliser, params.policy, obs)))
    np.testing.assert_allclose(np.asarray(act(obs)), expected, atol=1e-6)
    np.testing.assert_allclose(np.asarray(act(-obs)), -expected, atol=1e-6)


@pytest.mark.parametrize("algo", ["sac", "apg"])
def test_sac_and_apg_policies_take_the_same_options_and_round_trip(tmp_path, algo):
    config = RunConfig.default(algo).replace(network={"hidden_layer_sizes": (16, 16)})
    assert config.network.odd_policy and config.network.per_axis_policy
    nets = checkpoint.network_factory(algo, **networks.factory_kwargs(config.network))(
        6, 3, preprocess_observations_fn=running_statistics.normalize
    )
    normaliser = running_statistics.init_state(specs.Array((6,), jnp.dtype("float32")))
    normaliser = running_statistics.update(normaliser, 0.5 + jax.random.normal(jax.random.PRNGKey(4), (256, 6)))
    params = (normaliser, nets.policy_network.init(jax.random.PRNGKey(5)))
    obs = jax.random.normal(jax.random.PRNGKey(7), (16, 6))
    out = nets.policy_network.apply(normaliser, params[1], obs)
    np.testing.assert_allclose(_loc(nets.policy_network.apply(normaliser, params[1], -obs)), -_loc(out), atol=1e-6)
    moved = _loc(nets.policy_network.apply(normaliser, params[1], obs.at[:, 0].add(1.0)))
    np.testing.assert_allclose(moved[:, 1:], _loc(out)[:, 1:], atol=1e-6)  # phi's error moves phi's action only
    np.testing.assert_allclose(_scale(nets.policy_network.apply(normaliser, params[1], -obs)), _scale(out), atol=1e-6)
    folder = checkpoint.save(tmp_path, 3, AgentParams(*params), config)
    assert checkpoint.load_config(folder)["network_factory_kwargs"]["odd_policy"] is True
    policy = checkpoint.load_policy(folder)
    act = jax.vmap(lambda o: policy.apply(policy.init(jax.random.PRNGKey(0)), o)[0])
    np.testing.assert_allclose(np.asarray(act(obs)), np.tanh(_loc(out)), atol=1e-6)


def _q(per_axis_critic, layer_norm=False, first_layer_scale=1.0):
    """A random critic (relu); `first_layer_scale` multiplies its first hidden layer's weights and bias."""
    nets = networks.make_sac_networks(
        6,
        3,
        preprocess_observations_fn=running_statistics.normalize,
        hidden_layer_sizes=(16, 16),
        activation=jax.nn.relu,
        per_axis_critic=per_axis_critic,
        **({"q_network_layer_norm": True} if layer_norm else {}),
    )
    normaliser = running_statistics.init_state(specs.Array((6,), jnp.dtype("float32")))
    normaliser = running_statistics.update(normaliser, 0.7 + 2.0 * jax.random.normal(jax.random.PRNGKey(0), (512, 6)))
    params = nets.q_network.init(jax.random.PRNGKey(1))
    first = lambda path, leaf: leaf * first_layer_scale if "hidden_0" in jax.tree_util.keystr(path) else leaf  # noqa: E731
    params = jax.tree_util.tree_map_with_path(first, params)
    return lambda obs, act: np.asarray(nets.q_network.apply(normaliser, params, obs, act))


def _swap_roll(x, y):
    """`x` with its roll entries (angle and rate errors, or the roll action) taken from `y`."""
    roll = np.arange(x.shape[-1]) < {6: 2, 3: 1}[x.shape[-1]]  # obs [e_phi, e_phidot, ...], action [a_phi, ...]
    return np.where(roll, y, x)


@pytest.mark.parametrize("per_axis_critic", [True, False])
def test_a_per_axis_critic_is_a_sum_over_the_axes_and_brax_critic_is_not(per_axis_critic):
    # An additive Q(s, a) = sum_i q(s_i, a_i) meets Q(x) + Q(y) = Q(x with y's roll) + Q(y with x's roll).
    q = _q(per_axis_critic)
    k1, k2, k3, k4 = jax.random.split(jax.random.PRNGKey(3), 4)
    ox, oy = 2.0 * np.asarray(jax.random.normal(k1, (64, 6))), 2.0 * np.asarray(jax.random.normal(k2, (64, 6)))
    ax, ay = (
        np.asarray(jax.random.uniform(k3, (64, 3), minval=-1, maxval=1)),
        np.asarray(jax.random.uniform(k4, (64, 3), minval=-1, maxval=1)),
    )
    lhs = q(ox, ax) + q(oy, ay)
    rhs = q(_swap_roll(ox, oy), _swap_roll(ax, ay)) + q(_swap_roll(oy, ox), _swap_roll(ay, ax))
    assert lhs.shape == (64, 2)
    gap = np.abs(lhs - rhs).max()
    if per_axis_critic:
        assert gap < 1e-5 * np.abs(lhs).max()
    else:
        assert gap > 1e-3 * np.abs(lhs).max()


def test_per_axis_critic_needs_three_axes():
    with pytest.raises(ValueError, match="per_axis_critic"):
        networks.make_sac_networks(8, 3, per_axis_critic=True)


@pytest.mark.parametrize("per_axis_critic", [True, False])
def test_critic_layer_norm_makes_q_blind_to_the_scale_of_a_relu_layer_before_it(per_axis_critic):
    # relu(c z) = c relu(z) for c > 0, and a layer norm divides c out again; without one the scale passes through.
    obs = 2.0 * np.asarray(jax.random.normal(jax.random.PRNGKey(5), (64, 6)))
    act = np.asarray(jax.random.uniform(jax.random.PRNGKey(6), (64, 3), minval=-1, maxval=1))
    normed, scaled = _q(per_axis_critic, True)(obs, act), _q(per_axis_critic, True, 10.0)(obs, act)
    assert np.abs(normed - scaled).max() < 1e-3 * np.abs(normed).max()
    plain, plain_scaled = _q(per_axis_critic)(obs, act), _q(per_axis_critic, False, 10.0)(obs, act)
    assert np.abs(plain - plain_scaled).max() > 0.5 * np.abs(plain).max()


def test_the_sac_config_records_its_critic_layer_norm_for_the_checkpoint():
    config = RunConfig.default("sac")
    assert config.network.factory_kwargs()["q_network_layer_norm"] is True
    off = config.replace(network={"critic_layer_norm": False})
    assert off.network.factory_kwargs()["q_network_layer_norm"] is False


@pytest.mark.parametrize("per_axis_critic", [True, False])
def test_critic_activation_changes_the_critics_only(per_axis_critic):
    def nets(activation, **critic):
        kwargs = {"hidden_layer_sizes": (16, 16), "per_axis_critic": per_axis_critic, "odd_policy": True}
        return networks.make_sac_networks(6, 3, activation=activation, **kwargs, **critic)

    mixed, relu, swish = nets(jax.nn.swish, critic_activation="relu"), nets(jax.nn.relu), nets(jax.nn.swish)
    obs = 2.0 * jax.random.normal(jax.random.PRNGKey(5), (64, 6))
    act = jax.random.uniform(jax.random.PRNGKey(6), (64, 3), minval=-1, maxval=1)
    q_params, policy_params = (
        mixed.q_network.init(jax.random.PRNGKey(1)),
        mixed.policy_network.init(jax.random.PRNGKey(2)),
    )
    q = {
        name: n.q_network.apply(None, q_params, obs, act)
        for name, n in (("mixed", mixed), ("relu", relu), ("swish", swish))
    }
    policy = {
        name: n.policy_network.apply(None, policy_params, obs)
        for name, n in (("mixed", mixed), ("relu", relu), ("swish", swish))
    }
    np.testing.assert_array_equal(q["mixed"], q["relu"])
    np.testing.assert_array_equal(policy["mixed"], policy["swish"])
    assert np.abs(q["mixed"] - q["swish"]).max() > 1e-3 and np.abs(policy["mixed"] - policy["relu"]).max() > 1e-3


def test_the_sac_config_records_its_critic_activation_for_the_checkpoint(tmp_path):
    config = RunConfig.default("sac")
    assert "critic_activation" not in config.network.factory_kwargs()  # the policy's, as checkpoints before it
    relu = config.replace(network={"critic_activation": "relu", "hidden_layer_sizes": (8, 8)})
    nets = checkpoint.config_network_factory(relu)(6, 3, preprocess_observations_fn=running_statistics.normalize)
    normaliser = running_statistics.init_state(specs.Array((6,), jnp.dtype("float32")))
    folder = checkpoint.save(
        tmp_path, 1, AgentParams(normaliser, nets.policy_network.init(jax.random.PRNGKey(0))), relu
    )
    kwargs = checkpoint.load_config(folder)["network_factory_kwargs"]
    assert kwargs["critic_activation"] == "relu" and kwargs["activation"] == jax.nn.swish.__name__  # silu
    loaded = checkpoint.load(folder)
    assert np.isfinite(loaded.policy().apply((), jnp.ones(6))[0]).all()
    with pytest.raises(ValueError, match="critic_activation must be one of"):
        config.replace(network={"critic_activation": "sigmoid"}).validate()
