"""A Stable-Baselines3 `VecEnv` over the batched jitted core (needs the `sb3` extra).

SB3 rejects Gymnasium vector envs, so this implements SB3's own interface with same-step autoreset:
an env whose episode ends returns its next episode's first observation at once, with the last one in
`infos[i]["terminal_observation"]`, `infos[i]["TimeLimit.truncated"]` true when time ran out, and
`infos[i]["episode"] = {"r", "l", "t"}` as SB3's `Monitor` writes it (so SB3 logs `ep_rew_mean` without a
wrapper). The other infos are empty (building per-env quantities for every env would cost more than the step);
`get_attr("x")`, `get_attr("reference")` and the other `EnvState` fields give them on demand.
"""

from __future__ import annotations

import operator
import time
from collections.abc import Sequence
from typing import Any

import gymnasium
import jax
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from quadsim_jax.adapters._batched import (
    EPISODE_OPTIONS,
    STEP_FIELDS,
    BatchedCore,
    check_num_envs,
    check_options,
    draw_seeds,
    episode_env,
    host_actions,
    make_core,
    make_spaces,
    seed_words,
    variant_label,
)
from quadsim_jax.adapters._rendering import check_render_mode, make_renderer, render_frames
from quadsim_jax.env import ACTION_SIZE, EnvState, QuadSimEnv

_STATE_FIELDS = tuple(EnvState.__dataclass_fields__)


class QuadSimVecEnv(VecEnv):
    """`num_envs` QuadSim envs as an SB3 `VecEnv`: float32 observations (num_envs, 6), actions in [-1, 1]^3.

    `seed(s)` gives env i the seed s + i at the next `reset()`, which starts it from the core's
    `env.reset(PRNGKey(seed))`; unseeded resets draw seeds from `np.random`. Build it from settings
    (any `EnvConfig` or `EnvParams` field) or from a core `env`.
    """

    def __init__(self, num_envs: int, env: QuadSimEnv | None = None, render_mode: str | None = None, **kwargs: Any):
        check_num_envs(num_envs)
        check_render_mode(render_mode)
        self.env = make_core(env, kwargs)
        observation_space, action_space = make_spaces(self.env)
        self._shared: dict[str, Any] = {
            "render_mode": render_mode,
            "observation_space": observation_space,
            "action_space": action_space,
            "config": self.env.config,
            "params": self.env.params,
        }
        self._core = BatchedCore.of(self.env, STEP_FIELDS)
        self._words: jax.Array | None = None
        self._actions: np.ndarray | None = None
        self._renderer = make_renderer(render_mode)
        super().__init__(int(num_envs), observation_space, action_space)
        self._returns = np.zeros(self.num_envs)
        self._lengths = np.zeros(self.num_envs, np.int64)
        self._start = time.time()

    def __repr__(self) -> str:
        return f"QuadSimVecEnv({variant_label(self.env)}, num_envs={self.num_envs})"

    def reset(self) -> VecEnvObs:
        """Fresh episodes for every env, seeded by the last `seed()` call and shaped by the last `set_options()`
        (`reference`, `initial_state`: the same keys for every env), both then forgotten."""
        try:
            options = [check_options(o, EPISODE_OPTIONS) for o in self._options]
            keys = {tuple(sorted(o)) for o in options}
            if len(keys) > 1:
                raise ValueError(f"set_options must give every env the same keys; got {sorted(keys)}")
            drawn = iter(draw_seeds(np.random.default_rng(np.random.randint(2**31)), self.num_envs))
            seeds = seed_words([next(drawn) if s is None else s for s in self._seeds])
        except (TypeError, ValueError):
            self._reset_seeds()  # refused once: the next reset starts from no seeds and no options
            self._reset_options()
            raise
        stacked = {key: np.stack([np.asarray(o[key]) for o in options]) for key in keys.pop()}
        episode = episode_env(self.env, stacked, self.num_envs)
        words = self._core.empty(self.num_envs) if self._words is None else self._words
        self._words, outputs = self._core.reset_episode(episode, words, seeds, np.ones(self.num_envs, bool))
        self._reset_seeds()
        self._reset_options()
        self._returns[:] = 0.0
        self._lengths[:] = 0
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._core.host(outputs)["obs"].astype(np.float32)

    def step_async(self, actions: np.ndarray) -> None:
        """Stores the actions for `step_wait`."""
        actions = host_actions(actions, self._core.dtype)
        if actions.shape != (self.num_envs, ACTION_SIZE):
            raise ValueError(f"actions must have shape ({self.num_envs}, {ACTION_SIZE}); got {actions.shape}")
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        """Steps every env in one call; ended episodes restart in the same step."""
        if self._words is None or self._actions is None:
            raise RuntimeError("call reset() and step_async() before step_wait()")
        self._words, outputs = self._core.step_autoreset(self._words, self._actions)
        self._actions = None
        out = self._core.host(outputs)
        terminated, truncated = out["terminated"][:, 0] > 0, out["truncated"][:, 0] > 0
        rewards = out["reward"][:, 0].astype(np.float32)
        self._returns += rewards
        self._lengths += 1
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        seconds = round(time.time() - self._start, 6)
        for i in np.flatnonzero(dones):
            infos[i]["terminal_observation"] = out["final_obs"][i].astype(np.float32)
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            infos[i]["episode"] = {"r": round(float(self._returns[i]), 6), "l": int(self._lengths[i]), "t": seconds}
        self._returns[dones] = 0.0
        self._lengths[dones] = 0
        return out["obs"].astype(np.float32), rewards, dones, infos

    def close(self) -> None:
        """Drops the device state."""
        self._words = None

    @property
    def state(self) -> EnvState:
        """The batched core `EnvState` (on the device)."""
        if self._words is None:
            raise RuntimeError("call reset() first")
        return self._core.state(self._words)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Per-env values of an `EnvState` field (NumPy) or of a setting all envs share."""
        indices = list(self._get_indices(indices))
        if attr_name in _STATE_FIELDS:
            values = jax.tree.map(np.asarray, getattr(self.state, attr_name))
            return [jax.tree.map(operator.itemgetter(i), values) for i in indices]
        if attr_name in self._shared:
            return [self._shared[attr_name] for _ in indices]
        raise AttributeError(f"{attr_name!r} is neither an EnvState field nor one of {sorted(self._shared)}")

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Refuses: the settings are fixed when the env is made (make another) and the state moves by `step`."""
        if attr_name in self._shared:
            raise AttributeError(f"{attr_name} is read-only: the envs' settings are fixed when made; make another env")
        raise AttributeError(f"{attr_name!r} cannot be set: an EnvState field moves by step and reset only")

    ENV_METHODS = ("get_wrapper_attr", "has_wrapper_attr", "set_wrapper_attr", "render")

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        """The result per env of one of `ENV_METHODS`, the methods of a Gymnasium env that make sense here
        (the envs are rows of one batched jitted function, not objects)."""
        indices = list(self._get_indices(indices))
        if method_name == "get_wrapper_attr":
            return self.get_attr(*method_args, indices=indices, **method_kwargs)
        if method_name == "has_wrapper_attr":
            return [self.has_attr(*method_args, **method_kwargs) for _ in indices]
        if method_name == "set_wrapper_attr":
            self.set_attr(*method_args, indices=indices, **method_kwargs)
            return [None for _ in indices]
        if method_name == "render":
            frames = self._frames(indices)
            if self.render_mode == "human":
                from quadsim_jax import render

                render.show(render.tile(frames))
                return [None for _ in indices]
            return frames
        raise AttributeError(f"env_method supports {', '.join(self.ENV_METHODS)}; got {method_name!r}")

    def env_is_wrapped(self, wrapper_class: type[gymnasium.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """False for every env: the envs are batched in one jitted function, not wrapped objects."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One (H, W, 3) uint8 frame per env (`quadsim_jax.render`)."""
        return self._frames(range(self.num_envs))

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """SB3's `VecEnv.render`: the envs' frames tiled; "human" shows them in a window (no OpenCV needed)."""
        if (mode or self.render_mode) == "human" and self.render_mode == "rgb_array":
            from quadsim_jax import render

            render.show(render.tile(self.get_images()))
            return None
        return super().render(mode)

    def _frames(self, indices) -> list[np.ndarray]:
        state = jax.tree.map(np.asarray, self.state)
        out = {"x": state.x, "reference": state.reference, "time": state.time[:, None], "torque": state.torque}
        self._renderer = self._renderer or make_renderer("rgb_array")
        return render_frames(self._renderer, out, indices)
