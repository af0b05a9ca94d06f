"""The scenarios' settings against hand-built envs and closed forms, and what a classical designer is given."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

from quadsim_jax import controllers as ctl
from quadsim_jax import make, make_paper_eval, rollout, scenarios
from quadsim_jax.agents.configs import RunConfig
from quadsim_jax.evaluation import paper_envs, robust_envs
from tests import paper_reference as ref
from train import study

# Each scenario written out by hand from the issue that defines it (the paper's noise variance is 0.01).
HAND_BUILT = {
    "nominal": {},
    "model-error": {"inertia_randomization": 0.3, "motor_randomization": 0.2},
    "lag": {"actuator_tau": 0.03},
    "delay": {"action_delay": 2},
    "saturation": {"motor_saturation": True},
    "noisy": {"stochastic": True, "process_noise_var": 0.1, "measurement_noise_var": 0.1},
    "all-at-once": {
        "inertia_randomization": 0.3,
        "motor_randomization": 0.2,
        "actuator_tau": 0.03,
        "action_delay": 1,
        "stochastic": True,
    },
}
ACTIONS = jax.random.uniform(jax.random.PRNGKey(7), (40, 3), minval=-1.0, maxval=1.0)


def _states(env):
    """The env's states under the fixed action sequence."""
    key = jax.random.PRNGKey(3)

    def body(state, action):
        state = env.step(state, action)
        return state, state

    return jax.lax.scan(body, env.reset(key), ACTIONS)[1]


def test_every_scenario_is_written_out_and_names_are_unique():
    assert set(HAND_BUILT) == set(scenarios.NAMES) and len(scenarios.NAMES) == len(set(scenarios.NAMES))
    assert scenarios.select("all") == scenarios.SCENARIOS
    assert [s.name for s in scenarios.select(["lag", "delay"])] == ["lag", "delay"]
    for bad in (["lag", "lag"], ["bogus"], []):
        with pytest.raises(ValueError, match="scenario"):
            scenarios.select(bad)


@pytest.mark.parametrize("name", list(HAND_BUILT))
def test_scenario_settings_reach_the_training_and_evaluation_envs(name):
    scenario, hand = scenarios.get(name), HAND_BUILT[name]
    expected = make(nonlinear=True, **hand)
    config = study.scenario_config(RunConfig.default("ppo"), scenario)
    trained = make(**config.env_settings())
    battery = study.Battery.of(scenario)
    if name == "nominal":  # the paper's four variants, as the study has always run them
        assert battery.variants == battery.names == study.evaluation.ALL_VARIANTS and not battery.env_kwargs
        battery = study.Battery(("nonlinear-deterministic",), {}, ("nominal",), "nominal", "nominal")
    evaluated = {
        **paper_envs(battery.variants, **battery.env_kwargs),
        **robust_envs(battery.variants, **battery.env_kwargs),
    }
    hand_paper = make_paper_eval(nonlinear=True, **hand)
    for env in (trained, *evaluated.values()):
        for field in (
            *("nonlinear", "stochastic", "action_delay", "motor_saturation"),
            *("inertia_randomization", "motor_randomization"),
        ):
            assert getattr(env.config, field) == getattr(expected.config, field), field
        for field in ("actuator_tau", "process_noise_var", "measurement_noise_var", "inertia", "w_max"):
            np.testing.assert_array_equal(getattr(env.params, field), getattr(expected.params, field), err_msg=field)
    if name != "nominal":  # the study's paper test is the scenario's env with the paper's step: same episode
        (paper,) = paper_envs(battery.variants, **battery.env_kwargs).values()
        got, want = _states(paper), _states(hand_paper)
        np.testing.assert_array_equal(np.asarray(got.x), np.asarray(want.x))
        np.testing.assert_array_equal(np.asarray(got.obs), np.asarray(want.obs))
    assert config.env.terminate_on_soft_limit is False and config.env.random_initial_attitude  # the trainer's own


def test_lag_follows_the_first_order_closed_form():
    env = make(nonlinear=False, **HAND_BUILT["lag"])
    state = env.step(env.reset(jax.random.PRNGKey(0)), jnp.ones(3))
    expected = ref.U_MAX * -np.expm1(-0.02 / 0.03)  # the command held for one 20 ms period
    np.testing.assert_allclose(np.asarray(state.torque), expected, rtol=1e-5)


def test_delay_holds_each_action_two_steps():
    states = _states(make(**HAND_BUILT["delay"]))
    torque = np.asarray(states.torque)
    np.testing.assert_array_equal(torque[:2], 0.0)
    np.testing.assert_allclose(torque[2:], np.asarray(ACTIONS[:-2]) * ref.U_MAX, rtol=1e-5)


def test_model_error_draws_within_its_bounds_and_varies():
    env = make(**HAND_BUILT["model-error"])
    states = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), 400))
    ratio = np.asarray(states.params.inertia) / ref.INERTIA
    b = np.asarray(states.params.thrust_coeff) / ref.B
    assert ratio.min() >= 0.7 - 1e-6 and ratio.max() <= 1.3 + 1e-6 and ratio.std() > 0.15
    assert b.min() >= 0.8 - 1e-6 and b.max() <= 1.2 + 1e-6


def test_noisy_measures_with_ten_times_the_paper_variance():
    env = make(**HAND_BUILT["noisy"], reference_mode="constant")
    states = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), 4000))
    noise = np.asarray(states.measured - states.x)
    np.testing.assert_allclose(noise.var(axis=0), 0.1, rtol=0.1)


def test_saturation_cuts_the_torque_of_full_commands_on_all_axes():
    env = make(**HAND_BUILT["saturation"])
    state = env.step(env.reset(jax.random.PRNGKey(0)), jnp.ones(3))
    torque = np.asarray(state.torque) / ref.U_MAX  # a rotor clips at 0: the rotors cannot give all three at once
    assert torque[0] < 0.8 and torque[2] < 0.9 and torque[1] == pytest.approx(1.0, rel=1e-5)
    free = make().step(make().reset(jax.random.PRNGKey(0)), jnp.ones(3))
    np.testing.assert_allclose(np.asarray(free.torque), ref.U_MAX, rtol=1e-5)


@pytest.mark.parametrize("name", [n for n in HAND_BUILT if n != "nominal"])
def test_classical_designs_use_the_nominal_model(name):
    scenario = scenarios.get(name)
    (env,) = paper_envs((scenario.variant,), **scenario.env_kwargs).values()
    design = scenarios.nominal_design(env)
    assert design.config.action_delay == 0 and not design.config.motor_saturation
    assert design.config.inertia_randomization == 0 and design.config.motor_randomization == 0
    assert float(design.params.actuator_tau) == 0.0
    np.testing.assert_array_equal(design.params.measurement_noise_var, env.params.measurement_noise_var)
    _, _, ad, bd = _paper_model()
    gain = np.linalg.solve(np.diag(ref.R_C) + bd.T @ _dare(ad, bd) @ bd, bd.T @ _dare(ad, bd) @ ad)
    np.testing.assert_allclose(ctl.lqr_gain(design), gain, rtol=1e-6, atol=1e-9)
    structured = scenarios.nominal_design(env, structure=True)
    assert structured.config.action_delay == env.config.action_delay
    assert structured.config.motor_saturation == env.config.motor_saturation
    assert float(structured.params.actuator_tau) == float(env.params.actuator_tau)
    assert structured.config.inertia_randomization == 0


def _paper_model():
    a = np.zeros((6, 6))
    a[0, 1] = a[2, 3] = a[4, 5] = 1.0
    b = np.zeros((6, 3))
    b[[1, 3, 5], [0, 1, 2]] = ref.U_MAX / ref.INERTIA
    block = scipy.linalg.expm(np.block([[a, b], [np.zeros((3, 9))]]) * 0.02)
    return a, b, block[:6, :6], block[:6, 6:]


def _dare(ad, bd):
    return scipy.linalg.solve_discrete_are(ad, bd, ref.Q, np.diag(ref.R_C))


@pytest.mark.parametrize("name", ["lag", "delay", "all-at-once"])
def test_nmpc_tracks_the_lag_and_the_commands_in_flight(name):
    scenario = scenarios.get(name)
    env = make_paper_eval(
        nonlinear=True, **{**scenario.env_kwargs, "inertia_randomization": 0.0, "motor_randomization": 0.0}
    )
    policy = ctl.nmpc(scenarios.nominal_design(env, structure=True), horizon=8, max_iter=10)

    def body(carry, _):
        state, memory = carry
        action, memory = policy.apply(memory, state.obs)
        state = env.step(state, action)
        return (state, memory), (state.torque, state.action_queue, memory.torque, memory.pending)

    start = (env.reset(jax.random.PRNGKey(0)), policy.init(jax.random.PRNGKey(1)))
    _, (torque, queue, estimate, pending) = jax.jit(lambda c: jax.lax.scan(body, c, None, length=12))(start)
    np.testing.assert_allclose(np.asarray(estimate), np.asarray(torque), rtol=1e-4, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(pending), np.asarray(queue))


def test_nmpc_with_the_delay_in_its_model_beats_the_nominal_design():
    (env,) = paper_envs(("nonlinear-deterministic",), **scenarios.get("delay").env_kwargs).values()
    rewards = {}
    for structure in (False, True):
        policy = ctl.nmpc(scenarios.nominal_design(env, structure), horizon=12, max_iter=30)
        rewards[structure] = float(
            jax.jit(lambda k, p=policy: rollout(env, p, k)[0].reward.sum())(jax.random.PRNGKey(0))
        )
    assert rewards[True] > rewards[False] + 0.02
