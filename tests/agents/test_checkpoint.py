"""Checkpoint round trip: the loaded policy acts exactly like the saved networks, normaliser included."""

import json
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.acme import running_statistics, specs  # noqa: E402

from quadsim_jax import Policy, make_paper_eval, rollout
from quadsim_jax.agents import checkpoint
from quadsim_jax.agents.configs import RunConfig
from tests.agents.fixtures import CONFIGS, random_params


def _reference_actions(algo, networks_, params, obs):
    """Mean action computed by hand: normalise, apply the policy MLP, tanh of the location half."""
    normed = (obs - params.normalizer.mean) / params.normalizer.std
    logits = networks_.policy_network.apply(
        running_statistics.init_state(specs.Array((6,), jnp.dtype("float32"))), params.policy, normed
    )
    return np.tanh(np.asarray(logits)[..., :3])


@pytest.mark.parametrize("algo", ["ppo", "sac", "apg"])
def test_round_trip_gives_the_same_actions(tmp_path, algo):
    networks_, params = random_params(algo, jax.random.PRNGKey(3))
    folder = checkpoint.save(tmp_path / "ckpt", 1234, params, CONFIGS[algo])
    assert folder.name == f"{1234:012d}"
    policy = checkpoint.load_policy(tmp_path / "ckpt")
    assert isinstance(policy, Policy)
    obs = 3.0 + 2.0 * jax.random.normal(jax.random.PRNGKey(4), (64, 6))
    actions = jax.jit(jax.vmap(lambda o: policy.apply(policy.init(jax.random.PRNGKey(0)), o)[0]))(obs)
    np.testing.assert_allclose(
        np.asarray(actions), _reference_actions(algo, networks_, params, obs), rtol=1e-5, atol=1e-6
    )
    assert checkpoint.load_config(folder)["algo"] == algo
    loaded = checkpoint.load(folder)
    assert loaded.algo == algo and loaded.config == CONFIGS[algo]  # the exact tree it was trained with
    again = jax.jit(jax.vmap(lambda o: loaded.policy().apply(None, o)[0]))(obs)
    np.testing.assert_array_equal(np.asarray(again), np.asarray(actions))
    assert (loaded.params.value is None) == (algo != "ppo")
    for saved, restored in zip(jax.tree.leaves(params), jax.tree.leaves(loaded.params), strict=True):
        np.testing.assert_array_equal(np.asarray(saved), np.asarray(restored))


def test_a_checkpoint_without_a_run_config_loads_and_a_damaged_one_is_refused(tmp_path):
    _, params = random_params("sac", jax.random.PRNGKey(5))
    folder = checkpoint.save(tmp_path, 3, params, CONFIGS["sac"])
    run_file = folder / checkpoint.RUN_CONFIG_FILE
    stored = json.loads(run_file.read_text())
    run_file.write_text(json.dumps(RunConfig.default("ppo").to_dict()))
    with pytest.raises(ValueError, match=f"{run_file} does not match its checksum"):
        checkpoint.load(folder)
    (folder / checkpoint.CHECKSUM_FILE).unlink()  # unchecked, as a checkpoint saved before checksums were
    with pytest.raises(ValueError, match="is a ppo config, but network_config.json says sac"):
        checkpoint.load(folder)
    run_file.write_text(json.dumps({**stored, "trainer": {**stored["trainer"], "tau": "fast", "rate": 1}}))
    with pytest.raises(ValueError, match=r"run_config.json is not a readable run config: trainer has no field"):
        checkpoint.load(folder)
    run_file.unlink()  # as a checkpoint written before run configs were stored
    loaded = checkpoint.load(folder)
    assert loaded.config is None and loaded.algo == "sac"


def test_loaded_policy_runs_inside_a_jitted_rollout(tmp_path):
    _, params = random_params("ppo", jax.random.PRNGKey(5))
    checkpoint.save(tmp_path, 7, params, CONFIGS["ppo"])
    policy = checkpoint.load_policy(tmp_path)
    traj, _ = jax.jit(lambda k: rollout(make_paper_eval(), policy, k))(jax.random.PRNGKey(0))
    assert traj.action.shape == (250, 3) and np.all(np.abs(np.asarray(traj.action)) <= 1.0)


def test_stochastic_policy_samples_around_the_mean(tmp_path):
    _, params = random_params("sac", jax.random.PRNGKey(6))
    checkpoint.save(tmp_path, 1, params, CONFIGS["sac"])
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
    _, params = random_params("ppo", jax.random.PRNGKey(5))
    folder = checkpoint.save(tmp_path / "run", 7, params, CONFIGS["ppo"])
    (folder / checkpoint.CHECKSUM_FILE).unlink()  # unchecked: what the loader itself makes of damaged files
    config_file = folder / checkpoint.CONFIG_FILE
    good = config_file.read_text()
    config_file.write_text("{ not json")
    with pytest.raises(ValueError, match=str(config_file)):
        checkpoint.load(folder)
    config_file.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ValueError, match=str(config_file)):
        checkpoint.load(folder)
    claimed = json.loads(good)
    claimed["observation_size"] = 7
    config_file.write_text(json.dumps(claimed))
    with pytest.raises(ValueError, match="observation_size 7"):
        checkpoint.load(folder)
    config_file.write_text(good)
    for item in folder.iterdir():
        if item.name not in (checkpoint.CONFIG_FILE, checkpoint.RUN_CONFIG_FILE) and item.is_file():
            item.write_bytes(b"\x00broken")
    with pytest.raises(ValueError, match="no readable parameters"):
        checkpoint.load(folder)


def test_a_flipped_bit_or_an_edited_config_is_refused_naming_the_file(tmp_path):
    _, params = random_params("ppo", jax.random.PRNGKey(5))
    folder = checkpoint.save(tmp_path, 7, params, CONFIGS["ppo"])
    assert sorted(json.loads((folder / checkpoint.CHECKSUM_FILE).read_text())) == sorted(
        str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file() and p.name != checkpoint.CHECKSUM_FILE
    )
    data = max((p for p in folder.rglob("*") if p.is_file()), key=lambda p: p.stat().st_size)  # the arrays
    good = data.read_bytes()
    flipped = bytearray(good)
    flipped[len(good) // 2] ^= 0x10
    data.write_bytes(bytes(flipped))
    with pytest.raises(ValueError, match=f"{data} does not match its checksum"):
        checkpoint.load(folder)
    data.write_bytes(good)
    config_file = folder / checkpoint.CONFIG_FILE
    edited = json.loads(config_file.read_text())
    edited["network_factory_kwargs"]["odd_policy"] = not edited["network_factory_kwargs"].get("odd_policy", True)
    config_file.write_text(json.dumps(edited))
    with pytest.raises(ValueError, match=f"{config_file} does not match its checksum"):
        checkpoint.load(folder)
    (folder / checkpoint.CHECKSUM_FILE).unlink()
    (folder / checkpoint.RUN_CONFIG_FILE).unlink()
    edited["network_factory_kwargs"]["policy_hidden_layer_sizes"] = [8, 4]  # arrays the stored ones are not
    config_file.write_text(json.dumps(edited))
    with pytest.raises(ValueError, match="builds a policy network of other arrays than those stored"):
        checkpoint.load(folder)


def test_a_save_over_an_existing_step_replaces_it_whole(tmp_path):
    _, first = random_params("sac", jax.random.PRNGKey(1))
    _, second = random_params("sac", jax.random.PRNGKey(2))
    checkpoint.save(tmp_path, 5, first, CONFIGS["sac"])
    folder = checkpoint.save(tmp_path, 5, second, CONFIGS["sac"])
    assert [p.name for p in tmp_path.iterdir()] == [folder.name]  # no staging folder left behind
    for saved, loaded in zip(jax.tree.leaves(second), jax.tree.leaves(checkpoint.load(folder).params), strict=True):
        np.testing.assert_array_equal(np.asarray(saved), np.asarray(loaded))


def test_a_population_stacks_the_seeds_and_acts_like_each_checkpoint(tmp_path):
    folders, expected = [], []
    obs = 3.0 + 2.0 * jax.random.normal(jax.random.PRNGKey(4), (16, 6))
    for seed in range(3):
        networks_, params = random_params("sac", jax.random.PRNGKey(10 + seed))
        folders.append(checkpoint.save(tmp_path / f"seed{seed}", 5, params, CONFIGS["sac"]))
        expected.append(_reference_actions("sac", networks_, params, obs))
    policy_of, stacked = checkpoint.load_population(folders)
    assert {np.shape(leaf)[0] for leaf in jax.tree.leaves(stacked)} == {3}

    def actions(row):
        policy = policy_of(row)
        return jax.vmap(lambda o: policy.apply(policy.init(jax.random.PRNGKey(0)), o)[0])(obs)

    np.testing.assert_allclose(np.asarray(jax.jit(jax.vmap(actions))(stacked)), np.stack(expected), atol=1e-5)
    _, other = random_params("apg", jax.random.PRNGKey(1))
    odd = checkpoint.save(tmp_path / "apg", 5, other, CONFIGS["apg"])
    with pytest.raises(ValueError, match="share one network config"):
        checkpoint.load_population([folders[0], odd])


@pytest.mark.parametrize("algo", ["ppo", "sac", "apg"])
def test_population_like_is_what_the_saved_checkpoints_load_as(tmp_path, algo):
    """The params and policy `population_like` builds before training (to compile the paper's test) have the tree
    of the saved checkpoints, and its policy acts as theirs on their params (`test_trainers_cli` checks the arrays'
    dtypes against a trained run's)."""
    config = RunConfig.default(algo)
    folders = [
        checkpoint.save(tmp_path / f"seed{seed}", 5, random_params(algo, jax.random.PRNGKey(seed), config)[1], config)
        for seed in range(2)
    ]
    loaded_policy_of, loaded = checkpoint.load_population(folders)
    policy_of, like = checkpoint.population_like(config, 2)
    assert jax.tree.structure(like) == jax.tree.structure(loaded)
    assert [np.shape(x) for x in jax.tree.leaves(like)] == [np.shape(x) for x in jax.tree.leaves(loaded)]
    obs = 3.0 + 2.0 * jax.random.normal(jax.random.PRNGKey(4), (16, 6))

    def actions(make, row):
        policy = make(row)
        return jax.vmap(lambda o: policy.apply(policy.init(jax.random.PRNGKey(0)), o)[0])(obs)

    for row in range(2):
        params = jax.tree.map(lambda x, i=row: x[i], loaded)
        np.testing.assert_array_equal(actions(policy_of, params), actions(loaded_policy_of, params))


def test_resolve_searches_a_run_folders_depth_skipping_staging_hidden_and_linked_folders(tmp_path):
    _, params = random_params("apg", jax.random.PRNGKey(1))
    run = tmp_path / "run"
    final = checkpoint.save(run / "checkpoint" / "seed0" / "final", 9, params, CONFIGS["apg"])
    shutil.copytree(final, run / "checkpoint" / "seed0" / "best" / final.name)
    staging = final.parent / f".{10:012d}.999.tmp"  # what `save` builds before renaming: a later, unfinished step
    shutil.copytree(final, staging / f"{10:012d}")
    assert checkpoint.resolve(run) == checkpoint.resolve(run / "checkpoint") == final  # never the staging folder
    for unfinished in (staging, staging / f"{10:012d}"):
        with pytest.raises(ValueError, match=r"staging folder of an unfinished save"):
            checkpoint.load(unfinished)
    deeper = tmp_path / "deeper"  # a run folder one level further down than a run folder's checkpoints lie
    shutil.copytree(run / "checkpoint", deeper / "runs" / "checkpoint")
    (tmp_path / "hidden" / ".cache").mkdir(parents=True)
    shutil.copytree(final, tmp_path / "hidden" / ".cache" / final.name)
    (tmp_path / "linked").mkdir()
    (tmp_path / "linked" / "to_run").symlink_to(run, target_is_directory=True)
    for folder in (deeper, tmp_path / "hidden", tmp_path / "linked"):
        with pytest.raises(ValueError, match="at most 4 levels down"):
            checkpoint.resolve(folder)
    assert checkpoint.resolve(deeper / "runs") == deeper / "runs" / "checkpoint" / "seed0" / "final" / final.name
    assert checkpoint.resolve(tmp_path / "linked" / "to_run") == tmp_path / "linked" / "to_run" / final.relative_to(run)
    with pytest.raises(ValueError, match="does not exist"):
        checkpoint.resolve(tmp_path / "missing")
