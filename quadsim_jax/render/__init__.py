"""Attitude frames of the quadcopter for `render_mode="rgb_array"` / `"human"` and episode animations.

`AttitudeRenderer.frame` draws one (H, W, 3) uint8 picture; `render_trajectory` renders an episode, `save_gif`
writes frames to an animated GIF and `show` puts a frame in an interactive window where a display exists.
"""

from quadsim_jax.render.output import render_trajectory, require_display, save_gif, show, tile
from quadsim_jax.render.renderer import (
    AXIS_COLORS,
    ROTOR_DIRECTIONS,
    SPIN,
    AttitudeRenderer,
    camera_basis,
    rotation_matrix,
    wrap_angle,
)

__all__ = [
    "AXIS_COLORS",
    "ROTOR_DIRECTIONS",
    "SPIN",
    "AttitudeRenderer",
    "camera_basis",
    "render_trajectory",
    "require_display",
    "rotation_matrix",
    "save_gif",
    "show",
    "tile",
    "wrap_angle",
]
