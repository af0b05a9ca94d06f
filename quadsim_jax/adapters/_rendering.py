"""The adapters' rendering: the render modes, the renderer an adapter needs and its `render()`'s frames."""

from __future__ import annotations

from typing import TYPE_CHECKING

import gymnasium
import numpy as np

if TYPE_CHECKING:  # rendering imports matplotlib: only for adapters that render
    from quadsim_jax.render import AttitudeRenderer

RENDER_MODES = ("rgb_array", "human")


def check_render_mode(render_mode: str | None) -> None:
    """Raises ValueError unless `render_mode` is None or one of `RENDER_MODES`; RuntimeError for "human"
    where no display exists."""
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(f"render_mode must be None or one of {RENDER_MODES}; got {render_mode!r}")
    if render_mode == "human":
        from quadsim_jax import render

        render.require_display()


def render_outputs(
    render_mode: str | None, renderer: AttitudeRenderer | None, out: dict[str, np.ndarray] | None, indices
) -> list[np.ndarray] | None:
    """`render()` of an adapter: the frames of the envs at `indices` ("rgb_array"), or None after showing them
    tiled ("human") or, with a warning, without a render mode."""
    if render_mode is None:
        gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
        return None
    if out is None:
        raise RuntimeError("call reset() before render()")
    frames = render_frames(renderer, out, indices)
    if render_mode == "human":
        from quadsim_jax import render

        render.show(render.tile(frames))
        return None
    return frames


def make_renderer(render_mode: str | None) -> AttitudeRenderer | None:
    """The renderer an adapter needs for `render_mode` (None without one)."""
    if render_mode is None:
        return None
    from quadsim_jax.render import AttitudeRenderer

    return AttitudeRenderer()


def render_frames(renderer: AttitudeRenderer, out: dict[str, np.ndarray], indices) -> list[np.ndarray]:
    """Frames of the envs at `indices` from host outputs holding `x`, `reference`, `time` and `torque`."""
    return [
        renderer.frame(out["x"][i], out["reference"][i], float(out["time"][i, 0]), out["torque"][i]) for i in indices
    ]
