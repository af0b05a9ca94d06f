"""The recipe for brax's own trainers: their arguments at this package's defaults, and the README's recipe run."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from quadsim_jax.adapters.brax import wrap_for_training
from quadsim_jax.agents import brax_recipe
from quadsim_jax.agents.configs import RunConfig


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_training_kwargs_are_brax_train_arguments_at_this_package_defaults(algo):
    import inspect

    from brax.training.agents.ppo import train as ppo
    from brax.training.agents.sac import train as sac

    kwargs = brax_recipe.training_kwargs(algo, seed=3)
    assert set(kwargs) <= set(inspect.signature({"ppo": ppo, "sac": sac}[algo].train).parameters)
    config = RunConfig.default(algo)
    assert kwargs["num_timesteps"] == config.trainer.num_timesteps and kwargs["seed"] == 3
    assert kwargs["learning_rate"] == config.trainer.learning_rate and kwargs["episode_length"] == 250
    core = kwargs["environment"].core.config
    assert not core.terminate_on_soft_limit and core.random_initial_attitude, "the training env, as this package's"
    assert kwargs["eval_env"].core.config.reference_mode == "random" and kwargs["wrap_env_fn"] is wrap_for_training
    with pytest.raises(ValueError, match="algo must be one of ppo, sac"):
        brax_recipe.training_kwargs("apg")


@pytest.mark.skipif(
    tuple(int(part) for part in jax.__version__.split(".")[:2]) >= (0, 10), reason="brax's own trainers need jax < 0.10"
)
@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_brax_own_trainers_run_the_recipe_and_give_an_odd_policy(algo):
    from brax.training.agents.ppo import train as ppo
    from brax.training.agents.sac import train as sac

    short = {"ppo": {"num_timesteps": 20480 * 2}, "sac": {"num_timesteps": 8192 + 512, "num_envs": 32}}[algo]
    make_policy, params, metrics = {"ppo": ppo, "sac": sac}[algo].train(
        **brax_recipe.training_kwargs(algo, num_evals=2, num_eval_envs=4, **short)
    )
    assert np.isfinite(float(metrics["eval/episode_reward"]))
    act = brax_recipe.policy(make_policy, params)
    obs = jnp.array([0.4, -1.0, -0.2, 0.3, 1.1, 0.5])
    a, _ = act.apply((), obs)
    minus, _ = act.apply((), -obs)
    np.testing.assert_allclose(np.asarray(minus), -np.asarray(a), atol=1e-6)  # the odd policy: no torque offset
    assert np.all(np.abs(np.asarray(a)) <= 1.0) and np.any(np.abs(np.asarray(a)) > 0)
    sampled = brax_recipe.policy(make_policy, params, deterministic=False)
    draws = [np.asarray(sampled.apply(sampled.init(jax.random.PRNGKey(k)), obs)[0]) for k in range(2)]
    assert not np.allclose(draws[0], draws[1]), "a stochastic policy draws its noise from its own key"


@pytest.mark.slow
@pytest.mark.skipif(
    tuple(int(part) for part in jax.__version__.split(".")[:2]) >= (0, 10), reason="brax's own trainers need jax < 0.10"
)
def test_the_readme_brax_recipe_runs_as_written(capsys):
    import pathlib
    import re

    readme = (pathlib.Path(__file__).resolve().parents[2] / "README.md").read_text()
    (block,) = [b for b in re.findall(r"```python\n(.*?)```", readme, flags=re.S) if "from brax.training.agents" in b]
    exec(compile(block, "README.md", "exec"), {"__name__": "__main__"})
    assert -1.5 < float(capsys.readouterr().out.strip().splitlines()[-1]) < 0, "a controller, well above a null policy"
