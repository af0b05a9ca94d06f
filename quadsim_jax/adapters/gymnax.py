"""gymnax `Environment` adapter over `QuadSimEnv`, for gymnax-protocol trainers (purejaxrl, rejax) and wrappers.

`make(**settings)` gives gymnax 1.x's step, `(obs, state, reward, terminated, truncated, info)`;
`make_legacy(**settings)` the same env with gymnax 0.0.9's `(obs, state, reward, done, info)`, `done` being
terminated or truncated, which purejaxrl and rejax 0.1 unpack. Spaces are the installed gymnax's `Box`es, so
either works with gymnax 0.0.9 or 1.x (`pip install "quadsim-jax[gymnax]"` installs 0.0.9, which runs on every
supported jax; gymnax 1.x asks for jax < 0.12 and gymnasium < 1.4).

- Keys: every random draw comes from the keys passed in. `reset_env(key, params)` is the core's
  `reset(key, params.env)`; `step_env(key, ...)` steps with `key` as the state's key (the step's noise).
- Auto-reset: where a step ends the episode, `step` returns the first observation and state of the core's
  next episode (`QuadSimEnv.next_episode` from the reset half of the key: a new reference, new randomised
  parameters, `reset_mode` honoured), while `reward`, the flags and `info["final_observation"]` are the
  finished step's.
- Truncation: the time limit `t_end` is `truncated`, never `terminated`; `info` holds `terminated`,
  `truncated`, `final_observation` and `discount` (0.0 where terminated, else 1.0: the bootstrap mask). The
  five-value step folds truncation into `done`; a trainer that bootstraps at the time limit reads
  `info["truncated"]`.
- Params: `GymnaxParams.env` are the parameters an episode starts from, randomised at each reset where the
  settings ask (`inertia_randomization`, `motor_randomization`); a step uses its episode's.
  `max_steps_in_episode` is the settings' episode length, read-only (another value raises when traced).

`rejax_config(algo, seed)` is the recipe for rejax on the training-ready env, `rejax_policy` a trained rejax agent as
a deterministic `Policy` for `rollout` and the paper's test.
"""

from __future__ import annotations

from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from gymnax.environments import environment, spaces

from quadsim_jax import variants
from quadsim_jax.adapters._batched import make_core, observation_bound
from quadsim_jax.config import EnvParams
from quadsim_jax.env import ACTION_SIZE, EnvState, QuadSimEnv, select
from quadsim_jax.rollout import Policy, stateless

NAME = "QuadSim-v0"


@struct.dataclass
class GymnaxParams:
    """gymnax's params: the core's parameters and the episode length."""

    env: EnvParams  # parameters each episode starts from (before its randomisation)
    max_steps_in_episode: int = struct.field(pytree_node=False)  # the settings' t_end, in env steps


@struct.dataclass
class GymnaxState:
    """gymnax's state: the core env's state."""

    core: EnvState

    @property
    def time(self) -> jax.Array:
        """() int32 env steps taken in this episode (gymnax's `time`)."""
        return self.core.step


class GymnaxQuadSimEnv(environment.Environment):
    """QuadSim behind gymnax's `Environment` protocol, with gymnax 1.x's six-value `step`.

    - observation: float32 (6,) tracking error `reference - x_measured`, angles wrapped to [-pi, pi), scaled as
      `observation_scale` says.
    - action: float32 (3,) in [-1, 1]; outside values are clipped and non-finite entries read 0.
    - reward: float32 () the paper's normalised quadratic cost, negated.
    - terminated: bool () a rate left its soft limit or the state went non-finite.
    - truncated: bool () `t_end` reached.
    """

    def __init__(self, core: QuadSimEnv):
        self.core = core
        self._observation_bound = observation_bound(core).astype(np.float32)  # NumPy: spaces are built inside traces

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.core.config})"

    @property
    def default_params(self) -> GymnaxParams:
        """The core env's parameters and episode length."""
        return GymnaxParams(env=self.core.params, max_steps_in_episode=self.core.config.episode_steps)

    @partial(jax.jit, static_argnames=("self",))
    def reset(self, key: jax.Array, params: GymnaxParams | None = None) -> tuple[jax.Array, GymnaxState]:
        """Starts an episode from `key`."""
        return self.reset_env(key, self._checked(params))

    @partial(jax.jit, static_argnames=("self",))
    def step(
        self, key: jax.Array, state: GymnaxState, action: jax.Array, params: GymnaxParams | None = None
    ) -> tuple[jax.Array, GymnaxState, jax.Array, jax.Array, jax.Array, dict[str, Any]]:
        """One step with auto-reset: `(obs, state, reward, terminated, truncated, info)`."""
        params = self._checked(params)
        key_step, key_reset = jax.random.split(key)
        stepped = self._core_step(key_step, state.core, action)
        fresh = self.core.next_episode(stepped.replace(key=key_reset), params.env)
        core = select(stepped.done, fresh, stepped)
        return core.obs, GymnaxState(core), stepped.reward, stepped.terminated, stepped.truncated, _info(stepped)

    def reset_env(self, key: jax.Array, params: GymnaxParams) -> tuple[jax.Array, GymnaxState]:
        """The core's `reset(key, params.env)`."""
        core = self.core.reset(key, params.env)
        return core.obs, GymnaxState(core)

    def step_env(
        self, key: jax.Array, state: GymnaxState, action: jax.Array, params: GymnaxParams
    ) -> tuple[jax.Array, GymnaxState, jax.Array, jax.Array, dict[str, Any]]:
        """One core step with `key` for its noise, no reset: `(obs, state, reward, terminated, info)`."""
        stepped = self._core_step(key, state.core, action)
        return stepped.obs, GymnaxState(stepped), stepped.reward, stepped.terminated, _info(stepped)

    def _core_step(self, key: jax.Array, core: EnvState, action: jax.Array) -> EnvState:
        return self.core.step(core.replace(key=key), jnp.asarray(action, core.x.dtype))

    def _checked(self, params: GymnaxParams | None) -> GymnaxParams:
        if params is None:
            return self.default_params
        steps = self.core.config.episode_steps
        if params.max_steps_in_episode != steps:
            raise ValueError(
                f"params.max_steps_in_episode must be the env's (t_end - t_start) * control_freq = {steps}; got "
                f"{params.max_steps_in_episode} (set t_end or control_freq in the settings to change it)"
            )
        return params

    def get_obs(
        self, state: GymnaxState, params: GymnaxParams | None = None, key: jax.Array | None = None
    ) -> jax.Array:
        """The state's observation."""
        return state.core.obs

    def is_terminal(self, state: GymnaxState, params: GymnaxParams) -> jax.Array:
        """Whether the episode ended at the last step (terminated or truncated)."""
        return state.core.done

    def is_terminated(self, state: GymnaxState, params: GymnaxParams) -> jax.Array:
        """Whether the last step terminated the episode."""
        return state.core.terminated

    def is_truncated(self, state: GymnaxState, params: GymnaxParams) -> jax.Array:
        """Whether the last step reached the time limit."""
        return state.core.truncated

    @property
    def name(self) -> str:
        """The env's name."""
        return NAME

    @property
    def num_actions(self) -> int:
        """The action dimension."""
        return ACTION_SIZE

    def action_space(self, params: GymnaxParams | None = None) -> spaces.Box:
        """float32 actions in [-1, 1]^3."""
        return spaces.Box(-1.0, 1.0, (ACTION_SIZE,), jnp.float32)

    def observation_space(self, params: GymnaxParams | None = None) -> spaces.Box:
        """float32 (6,) tracking errors within the Gymnasium adapter's bounds."""
        return spaces.Box(-self._observation_bound, self._observation_bound, self._observation_bound.shape, jnp.float32)


class LegacyGymnaxQuadSimEnv(GymnaxQuadSimEnv):
    """The same env with gymnax 0.0.9's five-value `step`: `(obs, state, reward, done, info)`."""

    @partial(jax.jit, static_argnames=("self",))
    def step(
        self, key: jax.Array, state: GymnaxState, action: jax.Array, params: GymnaxParams | None = None
    ) -> tuple[jax.Array, GymnaxState, jax.Array, jax.Array, dict[str, Any]]:
        """One step with auto-reset; `done` is terminated or truncated."""
        obs, state, reward, terminated, truncated, info = super().step(key, state, action, params)
        return obs, state, reward, terminated | truncated, info

    def step_env(
        self, key: jax.Array, state: GymnaxState, action: jax.Array, params: GymnaxParams
    ) -> tuple[jax.Array, GymnaxState, jax.Array, jax.Array, dict[str, Any]]:
        """One core step, no reset; `done` is terminated or truncated, as gymnax 0.0.9's `step_env` returns."""
        obs, state, reward, terminated, info = super().step_env(key, state, action, params)
        return obs, state, reward, terminated | info["truncated"], info


def _info(stepped: EnvState) -> dict[str, jax.Array]:
    return {
        "terminated": stepped.terminated,
        "truncated": stepped.truncated,
        "final_observation": stepped.obs,
        "discount": jnp.where(stepped.terminated, 0.0, 1.0).astype(stepped.reward.dtype),
    }


def make(env: QuadSimEnv | None = None, **settings: Any) -> tuple[GymnaxQuadSimEnv, GymnaxParams]:
    """The env (six-value step) and its default params, from settings or a core `env`, like `gymnax.make`."""
    adapted = GymnaxQuadSimEnv(make_core(env, settings))
    return adapted, adapted.default_params


def make_legacy(env: QuadSimEnv | None = None, **settings: Any) -> tuple[LegacyGymnaxQuadSimEnv, GymnaxParams]:
    """The env with gymnax 0.0.9's five-value step, for purejaxrl and rejax 0.1, and its default params."""
    adapted = LegacyGymnaxQuadSimEnv(make_core(env, settings))
    return adapted, adapted.default_params


# rejax's `create` keywords beside its defaults, per algorithm, on the training-ready env: PPO with its gradients
# clipped at norm 0.5 (SB3's, cleanrl's and purejaxrl's default; rejax's is none) for 1 M env steps.
REJAX_RECIPES: dict[str, dict[str, Any]] = {
    "ppo": {"total_timesteps": 1_000_000, "max_grad_norm": 0.5, "eval_freq": 100_000},
}


class RejaxRecipe(NamedTuple):
    """What `rejax.<ALGO>.create(env=env, env_params=params, **kwargs)` and its `train(key)` take."""

    env: LegacyGymnaxQuadSimEnv
    params: GymnaxParams
    kwargs: dict[str, Any]
    key: jax.Array  # rejax's PRNGKey(seed)


def rejax_config(algo: str = "ppo", seed: int = 0, variant: str = "nonlinear-deterministic") -> RejaxRecipe:
    """rejax's `algo` on `variant`'s training-ready env with this package's recipe (`REJAX_RECIPES`)."""
    if algo not in REJAX_RECIPES:
        raise ValueError(f"algo must be one of {tuple(REJAX_RECIPES)} (a recipe at LQR level); got {algo!r}")
    env, params = make_legacy(**variants.training_ready(variant))
    return RejaxRecipe(env, params, dict(REJAX_RECIPES[algo]), jax.random.PRNGKey(seed))


def rejax_policy(algo: Any, train_state: Any) -> Policy:
    """A trained rejax PPO or SAC (`algo`, its `train_state`) as a deterministic `Policy`: its Gaussian's mean
    (tanh-squashed for SAC), clipped to [-1, 1], after rejax's observation normaliser where it has one.

    rejax's own `make_act` samples: its evaluation is stochastic, and a fixed key would add a constant offset.
    """
    squash = jnp.tanh if type(algo).__name__ == "SAC" else (lambda a: a)

    def act(obs):
        if getattr(algo, "normalize_observations", False):
            obs = algo.normalize_obs(train_state.obs_rms_state, obs)
        mean = algo.actor.apply(train_state.actor_ts.params, obs[None], method=lambda m, o: m._action_dist(o).mean())
        return jnp.clip(squash(mean[0]), -1.0, 1.0)

    return stateless(act)
