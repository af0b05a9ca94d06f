"""Checkpoint round trip: the loaded policy acts exactly like the saved networks, normaliser included."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training import networks as networks_lib  # noqa: E402
from brax.training.acme import running_statistics, specs  # noqa: E402

from quadsim_jax import Policy, make_paper_eval, rollout
from quadsim_jax.agents import checkpoint

NETWORKS = {
    "ppo": {
        "policy_hidden_layer_sizes": (8, 8),
        "value_hidden_layer_sizes": (8,),
        "activation": networks_lib.ACTIVATION["swish"],
    },
    "sac": {"hidden_layer_sizes": (8, 8), "activation": networks_lib.ACTIVATION["relu"]},
    "apg": {"hidden_layer_sizes": (8,), "activation": networks_lib.ACTIVATION["elu"]},
}


def _params(algo, key):
    """Random networks and a normaliser fitted to shifted, scaled data (so normalisation matters)."""
    networks = checkpoint.network_factory(algo, **NETWORKS[algo])(
        6, 3, preprocess_observations_fn=running_statistics.normalize
    )
    k_pol, k_val, k_data = jax.random.split(key, 3)
    normaliser = running_statistics.init_state(specs.Array((6,), jnp.dtype("float32")))
    data = 3.0 + 2.0 * jax.random.normal(k_data, (512, 6))
    normaliser = running_statistics.update(normaliser, data)
    policy = networks.policy_network.init(k_pol)
    if algo == "ppo":
        return networks, (normaliser, policy, networks.value_network.init(k_val))
    return networks, (normaliser, policy)


def _reference_actions(algo, networks, params, obs):
    """Mean action computed by hand: normalise, apply the policy MLP, tanh of the location half."""
    normed = (obs - params[0].mean) / params[0].std
    logits = networks.policy_network.apply(
        running_statistics.init_state(specs.Array((6,), jnp.dtype("float32"))), params[1], normed
    )
    return np.tanh(np.asarray(logits)[..., :3])


@pytest.mark.parametrize("algo", ["ppo", "sac", "apg"])
def test_round_trip_gives_the_same_actions(tmp_path, algo):
    networks, params = _params(algo, jax.random.PRNGKey(3))
    folder = checkpoint.save(tmp_path / "ckpt", 1234, params, algo, NETWORKS[algo], True, 6, 3)
    assert folder.name == f"{1234:012d}"
    policy = checkpoint.load_policy(tmp_path / "ckpt")
    assert isinstance(policy, Policy)
    obs = 3.0 + 2.0 * jax.random.normal(jax.random.PRNGKey(4), (64, 6))
    actions = jax.jit(jax.vmap(lambda o: policy.apply(policy.init(jax.random.PRNGKey(0)), o)[0]))(obs)
    np.testing.assert_allclose(
        np.asarray(actions), _reference_actions(algo, networks, params, obs), rtol=1e-5, atol=1e-6
    )
    assert checkpoint.load_config(folder)["algo"] == algo
    _, _, loaded = checkpoint.load(folder)
    for saved, restored in zip(jax.tree.leaves(params), jax.tree.leaves(loaded)):
        np.testing.assert_array_equal(np.asarray(saved), np.asarray(restored))


def test_loaded_policy_runs_inside_a_jitted_rollout(tmp_path):
    _, params = _params("ppo", jax.random.PRNGKey(5))
    checkpoint.save(tmp_path, 7, params, "ppo", NETWORKS["ppo"], True, 6, 3)
    policy = checkpoint.load_policy(tmp_path)
    traj, _ = jax.jit(lambda k: rollout(make_paper_eval(), policy, k))(jax.random.PRNGKey(0))
    assert traj.action.shape == (250, 3) and np.all(np.abs(np.asarray(traj.action)) <= 1.0)


def test_stochastic_policy_samples_around_the_mean(tmp_path):
    networks, params = _params("sac", jax.random.PRNGKey(6))
    checkpoint.save(tmp_path, 1, params, "sac", NETWORKS["sac"], True, 6, 3)
    policy = checkpoint.load_policy(tmp_path, deterministic=False)
    obs = jnp.full((6,), 3.0)
    state = policy.init(jax.random.PRNGKey(0))
    first, state = policy.apply(state, obs)
    second, _ = policy.apply(state, obs)
    assert not np.allclose(np.asarray(first), np.asarray(second))


def test_bad_paths_and_algorithms_raise(tmp_path):
    with pytest.raises(ValueError, match="path"):
        checkpoint.load_policy(tmp_path / "missing")
    with pytest.raises(ValueError, match="algo"):
        checkpoint.network_factory("ddpg")


def test_damaged_checkpoints_are_refused_naming_the_file(tmp_path):
    _, params = _params("ppo", jax.random.PRNGKey(5))
    folder = checkpoint.save(tmp_path / "run", 7, params, "ppo", NETWORKS["ppo"], True, 6, 3)
    config_file = folder / checkpoint.CONFIG_FILE
    good = config_file.read_text()
    config_file.write_text("{ not json")
    with pytest.raises(ValueError, match=str(config_file)):
        checkpoint.load(folder)
    config_file.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ValueError, match=str(config_file)):
        checkpoint.load(folder)
    import json

    claimed = json.loads(good)
    claimed["observation_size"] = 7
    config_file.write_text(json.dumps(claimed))
    with pytest.raises(ValueError, match="observation_size 7"):
        checkpoint.load(folder)
    config_file.write_text(good)
    for item in folder.iterdir():
        if item.name != checkpoint.CONFIG_FILE and item.is_file():
            item.write_bytes(b"\x00broken")
    with pytest.raises(ValueError, match="no readable parameters"):
        checkpoint.load(folder)


def test_a_population_stacks_the_seeds_and_acts_like_each_checkpoint(tmp_path):
    folders, expected = [], []
    obs = 3.0 + 2.0 * jax.random.normal(jax.random.PRNGKey(4), (16, 6))
    for seed in range(3):
        networks, params = _params("sac", jax.random.PRNGKey(10 + seed))
        folders.append(checkpoint.save(tmp_path / f"seed{seed}", 5, params, "sac", NETWORKS["sac"], True, 6, 3))
        expected.append(_reference_actions("sac", networks, params, obs))
    policy_of, stacked = checkpoint.load_population(folders)
    assert {np.shape(leaf)[0] for leaf in jax.tree.leaves(stacked)} == {3}

    def actions(row):
        policy = policy_of(row)
        return jax.vmap(lambda o: policy.apply(policy.init(jax.random.PRNGKey(0)), o)[0])(obs)

    np.testing.assert_allclose(np.asarray(jax.jit(jax.vmap(actions))(stacked)), np.stack(expected), atol=1e-5)
    _, other = _params("apg", jax.random.PRNGKey(1))
    odd = checkpoint.save(tmp_path / "apg", 5, other, "apg", NETWORKS["apg"], True, 6, 3)
    with pytest.raises(ValueError, match="share one network config"):
        checkpoint.load_population([folders[0], odd])
