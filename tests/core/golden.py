"""Recorded trajectories of the env, for regression tests across refactorings and compilers.

The file in the repository was recorded on jax 0.9.2 (`RECORDED_ON`) after the substeps went axis by axis
(`dynamics.euler_rate_derivatives`); it matches the recording before it (commit 8ec0d85's, then bitwise
reproduced up to that change) within 1.4e-6. `tests/core/test_golden.py` checks today's code reproduces it
bit for bit on `RECORDED_ON` and within `FLOAT_TOLERANCE` on any other JAX. `python -m tests.core.golden`
would rewrite it.
"""

from __future__ import annotations

import pathlib

import jax
import jax.numpy as jnp
import numpy as np

import quadsim_jax

PATH = pathlib.Path(__file__).parent / "data" / "golden.npz"
RECORDED_ON = "0.9.2"  # the jax version the file was recorded on: bitwise there
# |replayed - recorded| <= FLOAT_TOLERANCE * max(1, |recorded|) elsewhere. A float32 step rounds at ~6e-8 relative;
# another compiler (jax 0.10-0.12) or the axis-by-axis rewrite moved these 60-step series by at most 1.4e-6.
FLOAT_TOLERANCE = 1e-5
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
    if jax.__version__ != RECORDED_ON:
        raise SystemExit(f"record on jax {RECORDED_ON} (this is {jax.__version__}), or change RECORDED_ON")
    PATH.parent.mkdir(exist_ok=True)
    np.savez_compressed(PATH, **record(lambda env: env.step_autoreset))
    print(f"wrote {PATH}")
