"""Episodes to frames, frames to an animated GIF, and a frame to an interactive window."""

from __future__ import annotations

import os
import sys

import numpy as np

from quadsim_jax import files
from quadsim_jax.render.renderer import AttitudeRenderer


def render_trajectory(
    x: np.ndarray,
    reference: np.ndarray,
    time: np.ndarray,
    torque: np.ndarray,
    stride: int = 1,
    renderer: AttitudeRenderer | None = None,
    spin: np.ndarray | None = None,
) -> np.ndarray:
    """(len(range(0, T + 1, stride)), H, W, 3) frames of an episode; torque (T, 3) is zero-padded at t = 0."""
    x = np.asarray(x, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    time = np.asarray(time, dtype=np.float64)
    torque = np.asarray(torque, dtype=np.float64)
    steps = len(x)
    if reference.shape != x.shape or x.ndim != 2 or x.shape[1] != 6 or time.shape != (steps,):
        raise ValueError(
            f"x, reference must be (T + 1, 6), time (T + 1,); got {x.shape}, {reference.shape}, {time.shape}"
        )
    if torque.shape == (steps - 1, 3):
        torque = np.concatenate([np.zeros((1, 3)), torque])
    elif torque.shape != (steps, 3):
        raise ValueError(f"torque must be (T, 3) = {(steps - 1, 3)} (or already padded); got {torque.shape}")
    if spin is not None:
        spin = np.asarray(spin, dtype=np.float64)
        if spin.shape == (steps - 1, 4):
            spin = np.concatenate([spin[:1], spin])
        elif spin.shape != (steps, 4):
            raise ValueError(f"spin must be (T, 4) or (T + 1, 4); got {spin.shape}")
    if int(stride) < 1:
        raise ValueError(f"stride must be a positive whole number; got {stride!r}")
    renderer = AttitudeRenderer() if renderer is None else renderer
    indices = range(0, steps, int(stride))
    frames = np.empty((len(indices), renderer.height, renderer.width, 3), dtype=np.uint8)
    for n, i in enumerate(indices):
        frames[n] = renderer.frame(x[i], reference[i], time[i], torque[i], None if spin is None else spin[i])
    return frames


def save_gif(frames: np.ndarray, path, fps: float = 25.0) -> None:
    """Writes (N, H, W, 3) uint8 frames to `path` as a looping GIF at `fps`, all on one shared palette (folders
    created; whole or not at all)."""
    from PIL import Image

    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or len(frames) == 0:
        raise ValueError(f"frames must be a non-empty (N, H, W, 3) array; got shape {frames.shape}")
    frames = np.ascontiguousarray(frames, dtype=np.uint8)
    sample = frames[np.unique(np.linspace(0, len(frames) - 1, 4).astype(int))]
    palette = Image.fromarray(np.concatenate(list(sample), axis=0)).quantize(255, method=Image.Quantize.MEDIANCUT)
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    duration = max(round(1000.0 / float(fps)), 10)
    with files.atomic_path(path) as temporary:
        images[0].save(
            temporary, format="GIF", save_all=True, append_images=images[1:], duration=duration, loop=0, disposal=1
        )


_window: dict = {}


def _has_display() -> bool:
    """Whether a windowing system is reachable (always assumed on Windows and macOS)."""
    if sys.platform in ("win32", "darwin"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _interactive_backends() -> set[str]:
    """Lower-case names of matplotlib's built-in interactive backends."""
    try:
        from matplotlib.backends import BackendFilter, backend_registry

        return {b.lower() for b in backend_registry.list_builtin(BackendFilter.INTERACTIVE)}
    except ImportError:
        from matplotlib import rcsetup

        return {b.lower() for b in rcsetup.interactive_bk}


_NO_DISPLAY = 'no display is available for render_mode="human"; use render_mode="rgb_array" and save the frames'


def require_display() -> None:
    """Raises RuntimeError, with what to do instead, where no windowing system is reachable."""
    if not _has_display():
        raise RuntimeError(f"{_NO_DISPLAY} (neither DISPLAY nor WAYLAND_DISPLAY is set)")


def tile(frames: list[np.ndarray]) -> np.ndarray:
    """One (H * rows, W * cols, 3) image of equally sized frames on a near-square grid, row by row."""
    frames = np.asarray(frames)
    count, height, width, channels = frames.shape
    cols = int(np.ceil(np.sqrt(count)))
    rows = -(-count // cols)
    grid = np.zeros((rows * cols, height, width, channels), frames.dtype)
    grid[:count] = frames
    return (
        grid.reshape(rows, cols, height, width, channels)
        .transpose(0, 2, 1, 3, 4)
        .reshape(rows * height, cols * width, channels)
    )


def show(frame: np.ndarray) -> None:
    """Shows an (H, W, 3) frame in a reused interactive matplotlib window; RuntimeError without a display."""
    require_display()
    advice = _NO_DISPLAY
    import matplotlib.pyplot as plt

    backend = plt.get_backend().lower()
    if backend not in _interactive_backends():
        raise RuntimeError(f"{advice} (matplotlib's backend {backend!r} is not interactive)")
    frame = np.asarray(frame)
    figure = _window.get("figure")
    if figure is None or not plt.fignum_exists(figure.number):
        figure = plt.figure("quadsim", figsize=(frame.shape[1] / 100, frame.shape[0] / 100), dpi=100)
        figure.subplots_adjust(0, 0, 1, 1)
        ax = figure.add_subplot()
        ax.set_axis_off()
        _window["figure"] = figure
        _window["image"] = ax.imshow(frame)
        plt.show(block=False)
    else:
        _window["image"].set_data(frame)
    figure.canvas.draw_idle()
    figure.canvas.flush_events()
    plt.pause(0.001)
