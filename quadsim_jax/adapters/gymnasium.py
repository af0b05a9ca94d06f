"""Gymnasium adapters over the jitted core: a `gymnasium.Env` and a batched `gymnasium.vector.VectorEnv`.

Both run on `quadsim_jax.adapters._batched.BatchedCore`: one jit dispatch and one device-to-host transfer
per step. Everything returned is NumPy.

Seeding: `reset(seed=s)` starts from the core's `env.reset(jax.random.PRNGKey(s mod 2**32))`, so the
adapter's trajectory is the core's for the same seed and actions. A later `reset()` without a seed starts
the core's next episode from the state's own key (`QuadSimEnv.next_episode`, honouring `reset_mode`).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import jax
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from gymnasium.wrappers import TimeLimit

from quadsim_jax.adapters._batched import (
    EPISODE_OPTIONS,
    INFO_FIELDS,
    STEP_FIELDS,
    BatchedCore,
    check_num_envs,
    check_options,
    draw_seeds,
    ended,
    episode_env,
    host_actions,
    make_core,
    make_spaces,
    seed_words,
    variant_label,
)
from quadsim_jax.adapters._rendering import RENDER_MODES, check_render_mode, make_renderer, render_outputs
from quadsim_jax.env import ACTION_SIZE, EnvState, QuadSimEnv


class QuadSimGymEnv(gymnasium.Env):
    """QuadSim as a `gymnasium.Env`: float32 NumPy observations (6,), actions in [-1, 1]^3.

    `info` holds the true state `x`, the `reference`, the realised `torque` (N m), the `rotor_speeds`
    (rad/s) realising it at hover thrust (negative squares clipped to 0) and the `time` (s).
    Build it from settings (any `EnvConfig` or `EnvParams` field) or from a core `env`.
    `render_mode="rgb_array"`: `render()` returns an (H, W, 3) uint8 frame of the attitude beside its
    reference (`quadsim_jax.render`); `"human"` shows each step in a window.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 50}

    def __init__(self, env: QuadSimEnv | None = None, render_mode: str | None = None, **kwargs: Any):
        check_render_mode(render_mode)
        self.env = make_core(env, kwargs)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": self.env.config.control_freq}
        self.observation_space, self.action_space = make_spaces(self.env)
        self._core = BatchedCore.of(self.env, STEP_FIELDS + INFO_FIELDS)
        self._words: jax.Array | None = None
        self._out: dict[str, np.ndarray] | None = None
        self._renderer = make_renderer(render_mode)
        self._true = np.ones(1, bool)

    def __repr__(self) -> str:
        return f"QuadSimGymEnv({variant_label(self.env)})"

    def render(self):
        """The current frame ("rgb_array"), or None after showing it ("human") or without a render mode."""
        frames = render_outputs(self.render_mode, self._renderer, self._out, [0])
        return None if frames is None else frames[0]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Starts an episode: fresh from `PRNGKey(seed)` if seeded or first, else the core's next episode.

        `options={"reference": (6,), "initial_state": (6,)}` sets either for this episode only.
        """
        super().reset(seed=seed)
        episode = episode_env(self.env, check_options(options, EPISODE_OPTIONS), 1)
        if episode is not None:
            seed = draw_seeds(self.np_random, 1)[0] if seed is None else seed
            words = self._core.empty(1) if self._words is None else self._words
            self._words, outputs = self._core.reset_episode(episode, words, seed_words([seed]), self._true)
        elif seed is None and self._words is not None:
            self._words, outputs = self._core.next_episode(self._words, self._true)
        else:
            seed = draw_seeds(self.np_random, 1)[0] if seed is None else seed
            words = self._core.empty(1) if self._words is None else self._words
            self._words, outputs = self._core.reset(words, seed_words([seed]), self._true)
        out = self._out = self._core.host(outputs)
        if self.render_mode == "human":
            self.render()
        return out["obs"][0].astype(np.float32), self._info(out)

    def step(self, action):
        """Advances one control period; `terminated` and `truncated` are the core's flags."""
        if self._words is None:
            raise RuntimeError("call reset() before step()")
        action = host_actions(action, self._core.dtype)
        if action.shape != (ACTION_SIZE,):
            raise ValueError(f"action must have shape ({ACTION_SIZE},); got {action.shape}")
        self._words, outputs = self._core.step(self._words, action[None])
        out = self._out = self._core.host(outputs)
        if self.render_mode == "human":
            self.render()
        return (
            out["obs"][0].astype(np.float32),
            float(out["reward"][0, 0]),
            bool(out["terminated"][0, 0]),
            bool(out["truncated"][0, 0]),
            self._info(out),
        )

    @property
    def state(self) -> EnvState:
        """The core `EnvState` of the current episode (on the device)."""
        if self._words is None:
            raise RuntimeError("call reset() first")
        return jax.tree.map(lambda leaf: leaf[0], self._core.state(self._words))

    @staticmethod
    def _info(out: dict[str, np.ndarray]) -> dict[str, Any]:
        info = {name: out[name][0] for name in INFO_FIELDS}
        info["time"] = float(info["time"][0])
        return info


def make_env(**kwargs: Any) -> gymnasium.Env:
    """The registered ids' entry point: a `QuadSimGymEnv` behind a `TimeLimit` at its own episode length.

    So `spec.max_episode_steps` is the episode length for any settings (`t_end`, `control_freq`); the env
    truncates at that same step, so the `TimeLimit` never ends an episode on its own.
    """
    env = QuadSimGymEnv(**kwargs)
    return TimeLimit(env, env.env.config.episode_steps)


class QuadSimVectorEnv(VectorEnv):
    """`num_envs` QuadSim envs stepped in one vmapped jitted call, with next-step autoreset.

    After a step that ends an env's episode, that env's next `step` ignores its action and returns the
    first observation of its next episode with reward 0 and both flags false (gymnasium's NEXT_STEP mode).
    `infos` carries the `QuadSimGymEnv` info quantities as (num_envs, ...) arrays with all-true `_name` masks.
    `render()` returns a tuple of one frame per env ("rgb_array", as Gymnasium's sync vector env does) or shows
    them tiled in one window ("human").
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": list(RENDER_MODES), "render_fps": 50}

    def __init__(self, num_envs: int, env: QuadSimEnv | None = None, render_mode: str | None = None, **kwargs: Any):
        check_num_envs(num_envs)
        check_render_mode(render_mode)
        self.env = make_core(env, kwargs)
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": self.env.config.control_freq}
        self.single_observation_space, self.single_action_space = make_spaces(self.env)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._core = BatchedCore.of(self.env, STEP_FIELDS + INFO_FIELDS)
        self._words: jax.Array | None = None
        self._ended = np.zeros(self.num_envs, bool)  # which envs' last step ended an episode
        self._out: dict[str, np.ndarray] | None = None
        self._renderer = make_renderer(render_mode)

    def __repr__(self) -> str:
        return f"QuadSimVectorEnv({variant_label(self.env)}, num_envs={self.num_envs})"

    def render(self):
        """One frame per env ("rgb_array"), or None after showing them tiled ("human") or without a mode."""
        frames = render_outputs(self.render_mode, self._renderer, self._out, range(self.num_envs))
        return None if frames is None else tuple(frames)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        """Fresh episodes; `seed` an int (env i gets seed + i) or a seed per env.

        `options`: `reset_mask` (which envs to reset), and `reference` / `initial_state` for this episode, (6,)
        for every env or (num_envs, 6).
        """
        options = check_options(options, ("reset_mask", *EPISODE_OPTIONS))
        seeds = self._seeds(seed)
        mask = options.get("reset_mask")
        if mask is None:
            mask = np.ones(self.num_envs, bool)
        elif not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
            raise ValueError(f"options['reset_mask'] must be a bool NumPy array of shape ({self.num_envs},)")
        elif self._words is None and not mask.all():
            raise ValueError("options['reset_mask'] must be all true at the first reset")
        words = self._core.empty(self.num_envs) if self._words is None else self._words
        episode = episode_env(self.env, options, self.num_envs)
        self._words, outputs = self._core.reset_episode(episode, words, seed_words(seeds), mask)
        out = self._out = self._core.host(outputs)
        self._ended = ended(out)
        return out["obs"].astype(np.float32), self._infos(out)

    def step(self, actions):
        """Steps every env (next-step autoreset); returns batched NumPy results."""
        if self._words is None:
            raise RuntimeError("call reset() before step()")
        actions = host_actions(actions, self._core.dtype)
        if actions.shape != (self.num_envs, ACTION_SIZE):
            raise ValueError(f"actions must have shape ({self.num_envs}, {ACTION_SIZE}); got {actions.shape}")
        restart = self._core.step_next_reset if self._ended.any() else self._core.step
        self._words, outputs = restart(self._words, actions)
        out = self._out = self._core.host(outputs)
        self._ended = ended(out)
        return (
            out["obs"].astype(np.float32),
            out["reward"][:, 0].astype(np.float64),
            out["terminated"][:, 0] > 0,
            out["truncated"][:, 0] > 0,
            self._infos(out),
        )

    @property
    def state(self) -> EnvState:
        """The batched core `EnvState` (on the device)."""
        if self._words is None:
            raise RuntimeError("call reset() first")
        return self._core.state(self._words)

    def _seeds(self, seed) -> list[int]:
        if seed is None:
            return draw_seeds(self.np_random, self.num_envs)
        if isinstance(seed, (int, np.integer)):
            super().reset(seed=int(seed))
            return [int(seed) + i for i in range(self.num_envs)]
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed must be an int or {self.num_envs} seeds (one per env); got {len(seeds)}")
        drawn = iter(draw_seeds(self.np_random, self.num_envs))
        return [next(drawn) if s is None else int(s) for s in seeds]

    def _infos(self, out: dict[str, np.ndarray]) -> dict[str, Any]:
        infos: dict[str, Any] = {}
        for name in INFO_FIELDS:
            value = out[name]
            infos[name] = value[:, 0] if value.shape[-1] == 1 else value
            infos[f"_{name}"] = np.ones(self.num_envs, bool)
        return infos
