"""The three trainers on tiny budgets: they learn, their seeds train as alone, one trace, start from params."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from quadsim_jax.agents import apg, driver
from quadsim_jax.agents.configs import RunConfig
from tests.agents.fixtures import TRAINERS

# The final battery cost, at most this share of zero torque's. PPO learns too slowly per env step for a budget
# this small: its learning test is tests/train/test_trainers_cli.py::test_short_ppo_run_learns.
LEARNED = {"sac": 0.6, "apg": 0.4}


def _train(trainer, config, seeds) -> driver.TrainResult:
    """`trainer` over `seeds` on one device, as `<algo>.train` runs it."""
    return driver.train(trainer, driver.Schedule.of(config.trainer), seeds, driver.local_devices(1))


def _distance(a, b) -> float:
    return sum(float(np.sum(np.abs(x - y))) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


@pytest.mark.slow
@pytest.mark.parametrize("algo", list(TRAINERS))
def test_seeds_in_one_program_learn_each_as_alone_with_one_trace_and_resume_from_params(algo):
    module, config = TRAINERS[algo]
    _, validation = driver.training_envs(config)
    trainer = module.make_trainer(config)
    traces = []

    def update(state):
        traces.append(1)
        return trainer.update(state)

    together = _train(trainer._replace(update=update), config, [3, 4])
    # every epoch and seed: one compiled update
    assert len(together.history) == config.trainer.num_evals and len(traces) == 1

    # It learns (the final battery cost well under zero torque's).
    if algo in LEARNED:
        zero = jax.jit(driver.validation_returns, static_argnums=(0, 1, 3))(
            validation, lambda obs, key: (jnp.zeros(3), {}), jax.random.PRNGKey(0), config.trainer.num_eval_envs
        )
        final = np.mean(together.history[-1]["eval_rewards"], axis=-1)
        assert np.all(final > LEARNED[algo] * float(np.mean(zero))), (final, np.mean(zero))

    # Seed 4 alone ends where it ended beside seed 3, up to float32 drift (XLA vectorises a batch of 2 seeds
    # differently from 1, and the gradient steps carry the last bits on), far below seed 3's distance. The seed
    # axis is the driver's, common to the three: APG, the quickest to compile, checks it.
    if algo == "apg":
        alone = _train(trainer, config, [4])
        drift = _distance(together.params[1], alone.params[0])
        assert drift < 0.02 * _distance(together.params[1], together.params[0]), drift

    # Initial params start a seed from the checkpoint: its networks, normaliser and validation returns.
    params = together.params[1]
    init = jax.vmap(trainer.init, in_axes=(0, None, None), axis_name=driver.DEVICE_AXIS)  # a device axis of one
    state = jax.tree.map(lambda x: x[0], init(jax.random.PRNGKey(9)[None], 0, params))
    started = trainer.params(state)
    assert _distance((started.policy, started.value), (params.policy, params.value)) == 0.0
    if algo == "sac":  # the replay prefill goes on updating the checkpoint's normaliser, as brax's SAC does
        assert int(started.normalizer.count) == int(params.normalizer.count) + config.trainer.prefill_steps
        return
    assert _distance(started.normalizer, params.normalizer) == 0.0
    returns = jax.jit(trainer.evaluate)(state, jax.random.PRNGKey(0))  # the driver's validation key
    np.testing.assert_allclose(returns, together.history[-1]["eval_rewards"][1], rtol=1e-5)


@pytest.mark.parametrize("algo", ["ppo", "apg"])
def test_init_compiled_at_o1_starts_from_the_same_state_to_the_bit(algo):
    module, config = TRAINERS[algo]
    trainer = module.make_trainer(config)
    init = jax.jit(lambda key: trainer.init(key, jnp.zeros((), jnp.int32), None))
    lowered = init.lower(jax.random.PRNGKey(3))
    fast = lowered.compile(driver.FAST_INIT_COMPILER_OPTIONS)(jax.random.PRNGKey(3))
    full = lowered.compile()(jax.random.PRNGKey(3))
    for a, b in zip(jax.tree.leaves(fast), jax.tree.leaves(full), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.slow
def test_make_train_is_one_jitted_train_of_a_key_vmapped_over_seeds_as_the_driver_trains():
    _, config = TRAINERS["apg"]
    keys = jnp.stack([jax.random.PRNGKey(3), jax.random.PRNGKey(4)])
    states, metrics = jax.jit(jax.vmap(apg.make_train(config)))(keys)
    updates = config.trainer.num_epochs * config.trainer.updates_per_eval
    assert jax.tree.leaves(metrics)[0].shape[:2] == (2, updates)  # a metric per seed and update
    params = jax.vmap(apg.make_trainer(config).params)(states)
    by_driver = _train(apg.make_trainer(config), config, [3, 4]).params
    for i in range(2):  # the same updates as the driver's epochs, up to float32 drift far below the seeds' distance
        row = jax.tree.map(lambda x, i=i: x[i], params)
        assert _distance(row, by_driver[i]) < 0.02 * _distance(by_driver[0], by_driver[1])
    with pytest.raises(ValueError, match="config must be a RunConfig of apg; got one of ppo"):
        apg.make_train(RunConfig.default("ppo"))


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_learning_rate_decays_linearly_to_its_final_fraction_at_the_last_gradient_step(algo):
    trainer, config = TRAINERS[algo]
    config = config.replace(trainer={"final_learning_rate": 0.25})
    schedule = driver.learning_rate_schedule(config.trainer)
    lr, steps = config.trainer.learning_rate, config.trainer.gradient_steps
    assert float(schedule(0)) == pytest.approx(lr)
    assert float(schedule(steps // 2)) == pytest.approx(lr * (1 - 0.75 * (steps // 2) / steps), rel=1e-6)
    assert float(schedule(steps)) == pytest.approx(0.25 * lr)
    states, metrics = jax.jit(trainer.make_train(config))(jax.random.PRNGKey(0))
    optimizer = states.optimizer_state if algo == "ppo" else states.policy_optimizer_state
    counts = {int(leaf) for leaf in jax.tree.leaves(optimizer) if jnp.ndim(leaf) == 0 and leaf.dtype == jnp.int32}
    assert counts == {steps}  # the schedule ends exactly where training does
    if algo == "ppo":  # the logged rate: the mean of the rates an update's minibatch steps took
        per_update = config.trainer.num_updates_per_batch * config.trainer.num_minibatches
        first = np.arange(len(metrics["learning_rate"])) * per_update
        expected = lr * (1 - 0.75 * (first + (per_update - 1) / 2) / steps)
        np.testing.assert_allclose(metrics["learning_rate"], expected, rtol=1e-5)
    default = RunConfig.default(algo).trainer
    assert driver.learning_rate_schedule(default) == default.learning_rate  # constant: the defaults' runs unchanged


def test_ppo_target_kl_skips_the_steps_after_a_minibatch_strays_and_no_step_below_it():
    trainer, config = TRAINERS["ppo"]

    def run(target_kl):
        states, metrics = jax.jit(trainer.make_train(config.replace(trainer={"target_kl": target_kl})))(
            jax.random.PRNGKey(0)
        )
        counts = {int(x) for x in jax.tree.leaves(states.optimizer_state) if jnp.ndim(x) == 0 and x.dtype == jnp.int32}
        return states.params, metrics, counts

    steps = config.trainer.gradient_steps
    off, off_metrics, off_counts = run(0.0)
    never, never_metrics, never_counts = run(1e6)
    assert off_counts == never_counts == {steps}
    np.testing.assert_array_equal(never_metrics["sgd_steps_taken"], 1.0)
    assert _distance(never, off) < 1e-6 * _distance(off, jax.tree.map(jnp.zeros_like, off))
    # The normaliser moves before each update's first minibatch, so its KL is above zero: no step is ever taken.
    _, always_metrics, always_counts = run(1e-12)
    assert always_counts == {0}
    np.testing.assert_array_equal(always_metrics["sgd_steps_taken"], 0.0)
    # At the median KL, some updates stop early and the rest run to the end.
    taken = run(float(np.median(off_metrics["kl_mean"])))[1]["sgd_steps_taken"]
    assert 0.0 < float(np.mean(taken)) < 1.0


@pytest.mark.parametrize("freeze_after", [1.0, 0.5, 0.01])
def test_ppo_normaliser_learns_from_the_updates_before_its_freeze_only(freeze_after):
    trainer, config = TRAINERS["ppo"]
    config = config.replace(trainer={"normalizer_freeze_after": freeze_after})
    states, _ = jax.jit(trainer.make_train(config))(jax.random.PRNGKey(0))
    per_update, total = config.trainer.steps_per_update, config.trainer.total_steps
    learning = [k for k in range(total // per_update) if k * per_update < int(freeze_after * total)]
    assert len(learning) == {1.0: total // per_update, 0.5: total // per_update // 2, 0.01: 1}[freeze_after]
    count = states.normalizer_params.count  # brax's UInt64: (hi, lo) 32-bit words
    assert int(count.hi) * 2**32 + int(count.lo) == len(learning) * per_update  # one sample per env step


def test_learning_rate_warms_up_linearly_from_zero_then_decays():
    _, config = TRAINERS["ppo"]
    trainer = config.replace(trainer={"learning_rate_warmup": 0.2, "final_learning_rate": 0.5}).trainer
    schedule, lr, steps = driver.learning_rate_schedule(trainer), trainer.learning_rate, trainer.gradient_steps
    warmup = round(0.2 * steps)
    rates = np.array([float(schedule(k)) for k in range(steps + 1)])
    closed = np.where(
        np.arange(steps + 1) < warmup,
        lr * np.arange(steps + 1) / warmup,
        lr * (1 - 0.5 * (np.arange(steps + 1) - warmup) / (steps - warmup)),
    )
    np.testing.assert_allclose(rates, closed, rtol=1e-6, atol=1e-9)
