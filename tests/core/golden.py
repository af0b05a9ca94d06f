"""Recorded trajectories of the env, for bitwise regression tests across refactorings of its state.

The file in the repository was recorded at commit 8ec0d85, before the state was slimmed (no measured state
or final observation stored for a deterministic batch, no params in a plain vmapped batch), through that
version's `step_autoreset` (which returned the state, with `final_obs` in it); `tests/core/test_golden.py`
checks today's code reproduces it bit for bit. `python -m tests.core.golden` would rewrite it.
"""

from __future__ import annotations

import pathlib

import jax
import jax.numpy as jnp
import numpy as np

import quadsim_jax

PATH = pathlib.Path(__file__).parent / "data" / "golden.npz"
NUM_ENVS, NUM_STEPS = 4, 60
# Deterministic settings only: the stochastic step's noise draws are not part of the recorded contract.
CASES: dict[str, dict] = {
    "linear": {},
    "nonlinear": {"nonlinear": True},
    "nonlinear-delay-saturation-lag": {
        "nonlinear": True,
        "action_delay": 2,
        "motor_saturation": True,
        "actuator_tau": 0.02,
    },
    "random-params-persistent": {
        "nonlinear": True,
        "inertia_randomization": 0.2,
        "motor_randomization": 0.1,
        "reset_mode": "persistent",
        "t_end": 0.3,
    },
    "short-episodes-random-attitude": {"random_initial_attitude": True, "t_end": 0.2, "integrator": "rk4"},
}
FIELDS = ("x", "obs", "reference", "torque", "reward", "terminated", "truncated", "time", "step")


def actions(case: str) -> np.ndarray:
    """(NUM_STEPS, NUM_ENVS, 3) actions in [-1.2, 1.2], a few outside the action box."""
    seed = sum(map(ord, case))
    return np.random.default_rng(seed).uniform(-1.2, 1.2, (NUM_STEPS, NUM_ENVS, 3)).astype(np.float32)


def record(step_autoreset):
    """{case/kind/field: array} of `NUM_STEPS` vmapped `step`s and `step_autoreset`s from a vmapped reset.

    `step_autoreset(env)` is a function `(state, action) -> (state, final_obs)`.
    """
    out = {}
    for case, kwargs in CASES.items():
        env = quadsim_jax.make(**kwargs)
        start = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(7), NUM_ENVS))
        kinds = {"step": lambda s, a, env=env: (env.step(s, a), s.obs), "autoreset": step_autoreset(env)}
        for kind, fn in kinds.items():

            def body(state, action, fn=fn):
                state, final_obs = jax.vmap(fn)(state, action)
                return state, ({f: getattr(state, f) for f in FIELDS}, final_obs)

            _, (series, final_obs) = jax.jit(lambda s, a, body=body: jax.lax.scan(body, s, a))(
                start, jnp.asarray(actions(case))
            )
            for field, values in series.items():
                out[f"{case}/{kind}/{field}"] = np.asarray(values)
            if kind == "autoreset":
                out[f"{case}/{kind}/final_obs"] = np.asarray(final_obs)
    return out


if __name__ == "__main__":  # only for a deliberate change of the recorded numbers
    PATH.parent.mkdir(exist_ok=True)
    np.savez_compressed(PATH, **record(lambda env: env.step_autoreset))
    print(f"wrote {PATH}")
