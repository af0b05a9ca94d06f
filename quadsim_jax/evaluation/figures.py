"""Figures of evaluated episodes, drawn on `matplotlib.figure.Figure` objects (no pyplot, no backend switch)."""

from __future__ import annotations

import math
import os

import jax
import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator

from quadsim_jax import files
from quadsim_jax import variants as variants_lib
from quadsim_jax.evaluation.metrics import AXES, SETTLING_BAND
from quadsim_jax.evaluation.statistics import mean_ci
from quadsim_jax.rollout import Trajectory

STATE_LABELS = ("phi", "phidot", "theta", "thetadot", "psi", "psidot")
STATE_UNITS = ("rad", "rad/s", "rad", "rad/s", "rad", "rad/s")
TORQUE_LABELS = ("U1 (roll)", "U2 (pitch)", "U3 (yaw)")
# The reference is drawn dashed, so no policy gets "--".
LINE_STYLES = ("-", "-.", ":", (0, (3, 1, 1, 1, 1, 1)), (0, (8, 2, 2, 2)), (0, (1, 1)), (0, (3, 4, 1, 4)))
PAPER_TEST = "the paper's step test: x0 = [pi/4, 0, 0, 0, 0, 0], reference [1, 0, 1, 0, 1, 0]"


def save(fig: Figure, path: str | os.PathLike, dpi: int = 120) -> str:
    """Writes `fig` to `path` (folders created; whole or not at all) and returns the path."""
    path = os.fspath(path)
    with files.atomic_path(path) as temporary:
        fig.savefig(temporary, dpi=dpi, format=os.path.splitext(path)[1][1:] or None)
    return path


def _figure(width: float, height: float, left: float, right: float, bottom: float, top: float) -> Figure:
    """A `width` x `height` inch figure whose subplots keep fixed margins, in inches (constrained layout measures
    every text at each save: a third of a figure's time)."""
    fig = Figure(figsize=(width, height))
    fig.subplots_adjust(left=left / width, right=1 - right / width, bottom=bottom / height, top=1 - top / height)
    return fig


def _style(index: int) -> dict:
    return {"color": f"C{index % 10}", "linestyle": LINE_STYLES[index % len(LINE_STYLES)], "lw": 1.3}


def _episode(trajectory: Trajectory, episode: int = 0) -> Trajectory:
    """Episode `episode` of a (possibly batched) trajectory, as NumPy arrays."""
    traj = jax.tree.map(np.asarray, trajectory)
    return jax.tree.map(lambda a: a[episode], traj) if traj.x.ndim == 3 else traj


def _end(traj: Trajectory) -> int | None:
    """Index into `time` / `x` of the state where the episode first terminated, or None."""
    hits = np.flatnonzero(np.asarray(traj.terminated))
    return int(hits[0]) + 1 if hits.size else None


def _target(angle: np.ndarray, reference: float) -> tuple[float, float]:
    """The reference the short way from `angle[0]` (where the unwrapped response heads) and the step's size."""
    step = (reference - angle[0] + math.pi) % (2.0 * math.pi) - math.pi
    return angle[0] + step, abs(step)


def _draw(ax, time, values, end, **style) -> None:
    """A line stopped at the termination index `end` (inclusive), marked there with an x and a dotted line."""
    stop = len(values) if end is None else min(end + 1, len(values))
    ax.plot(time[:stop], values[:stop], **style)
    if end is not None and end < len(values):
        label = None if any(line.get_label() == "terminated" for line in ax.lines) else "terminated"
        ax.plot([time[end]], [values[end]], "x", color=style.get("color"), ms=8, mew=2, label=label)
        ax.axvline(time[end], color=style.get("color"), linestyle=":", lw=1.0)


def step_response_figure(trajectories: dict[str, Trajectory], title: str) -> Figure:
    """One variant's episodes: rows phi, theta, psi; columns angle (with reference and 2 % band), rate, torque."""
    fig = _figure(13, 8, left=0.75, right=0.15, bottom=0.55, top=0.5)
    axes = fig.subplots(3, 3, sharex=True, gridspec_kw={"wspace": 0.25, "hspace": 0.1})
    for index, (label, trajectory) in enumerate(trajectories.items()):
        traj = _episode(trajectory)
        end = _end(traj)
        style = {**_style(index), "label": label}
        for row, entry in enumerate(AXES.values()):
            angle = np.unwrap(traj.x[:, entry])
            if index == 0:
                target, step = _target(angle, float(traj.reference[0, entry]))
                band = SETTLING_BAND * step
                axes[row, 0].axhline(target, color="k", linestyle="--", lw=0.9, label="reference")
                axes[row, 0].axhspan(target - band, target + band, color="0.5", alpha=0.2, label="2 % band")
            _draw(axes[row, 0], traj.time, angle, end, **style)
            _draw(axes[row, 1], traj.time, traj.x[:, entry + 1], end, **style)
            torque_end = None if end is None else end - 1
            _draw(axes[row, 2], traj.time[1:], traj.torque[:, row], torque_end, **style)
    for row, entry in enumerate(AXES.values()):
        axes[row, 0].set_ylabel(f"{STATE_LABELS[entry]} (rad, unwrapped)")
        axes[row, 1].set_ylabel(f"{STATE_LABELS[entry + 1]} (rad/s)")
        axes[row, 2].set_ylabel(f"{TORQUE_LABELS[row]} (N·m)")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    for col in range(3):
        axes[-1, col].set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.suptitle(title)
    return fig


def response_figure(
    trajectories: dict[str, dict[str, Trajectory]], axis: int = 0, episode: int = 0, title: str | None = None
) -> Figure:
    """Figure 2: state `axis` and its rate against time, one row per variant, one line per policy."""
    if axis % 2:
        raise ValueError(f"axis must be an angle entry (0, 2 or 4); got {axis}")
    variants = list(dict.fromkeys(v for per_policy in trajectories.values() for v in per_policy))
    fig = _figure(11, 2.6 * len(variants) + 0.6, left=0.75, right=0.15, bottom=0.55, top=0.65)
    axes = fig.subplots(len(variants), 2, squeeze=False, sharex=True, gridspec_kw={"wspace": 0.2, "hspace": 0.3})
    batched = False
    for row, variant in enumerate(variants):
        reference_drawn = False
        for index, (policy, per_variant) in enumerate(trajectories.items()):
            if variant not in per_variant:
                continue
            batched |= np.ndim(per_variant[variant].x) == 3
            traj = _episode(per_variant[variant], episode)
            end = _end(traj)
            for col, entry in enumerate((axis, axis + 1)):
                _draw(axes[row, col], traj.time, traj.x[:, entry], end, label=policy, **_style(index))
                if not reference_drawn:
                    axes[row, col].plot(traj.time, traj.reference[:, entry], "k--", lw=0.8, label="reference")
            reference_drawn = True
        name = variants_lib.get(variant).title
        for col, entry in enumerate((axis, axis + 1)):
            axes[row, col].set_title(f"{name}: {STATE_LABELS[entry]}", fontsize=9)
            axes[row, col].set_ylabel(f"{STATE_LABELS[entry]} ({STATE_UNITS[entry]})")
            axes[row, col].grid(alpha=0.3)
    for col in range(2):
        axes[-1, col].set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=7, loc="best")
    if title is None:
        test = f"the robust battery, episode {episode}" if batched else PAPER_TEST
        title = f"{STATE_LABELS[axis]} and {STATE_LABELS[axis + 1]} per variant, {test}"
    fig.suptitle(title)
    return fig


def plot_responses(
    trajectories: dict[str, dict[str, Trajectory]],
    path: str,
    axis: int = 0,
    episode: int = 0,
    title: str | None = None,
) -> str:
    """`response_figure` written to `path`."""
    return save(response_figure(trajectories, axis, episode, title), path)


def _curve(history: list[dict]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Env steps, mean and 95 % CI half-width of one run's evaluations."""
    steps, means, halves = [], [], []
    for h in history:
        if "eval_mean" in h:
            mean = h["eval_mean"]
        else:
            mean = np.mean(h["eval_rewards"]) if "eval_rewards" in h else h.get("eval_reward", math.nan)
        steps.append(float(h["env_steps"]))
        means.append(float(mean))
        halves.append(float(h.get("eval_ci95", math.nan)))
    return np.array(steps), np.array(means), np.array(halves)


def training_curve_figure(
    histories: list[list[dict]], labels: list[str], title: str, ylabel: str = "evaluation reward"
) -> Figure:
    """Eval reward against env steps, one line per run, on a log scale of the cost (-reward) when every
    evaluation scored below zero, better upwards, so the first evaluations and the last both read.

    One run: its band is the 95 % CI over the evaluation's episodes. Several runs on the same steps: thin lines per
    run and their mean with a 95 % t CI over the runs; each band is labelled with what it spans.
    """
    fig = _figure(7, 4, left=1.1, right=0.15, bottom=0.55, top=0.35)
    ax = fig.subplots()
    curves = [_curve(history) for history in histories]
    means = np.concatenate([mean for _, mean, _ in curves]) if curves else np.array([])
    finite = means[np.isfinite(means)]
    log = finite.size > 0 and bool(np.all(finite < 0))
    sign = -1.0 if log else 1.0  # plotted: the cost where the axis is logarithmic
    aligned = len(curves) > 1 and all(np.array_equal(c[0], curves[0][0]) for c in curves)
    for index, (label, (steps, mean, half)) in enumerate(zip(labels, curves)):
        style = _style(index) | ({} if len(curves) == 1 else {"lw": 0.8})
        ax.plot(steps, sign * mean, marker="o", ms=3 if len(curves) == 1 else 2, label=label, **style)
        ok = np.isfinite(half) & np.isfinite(mean)
        if len(curves) == 1 and ok.any():
            band = sign * (mean - half), sign * (mean + half)
            ax.fill_between(
                steps, *band, where=ok, color=style["color"], alpha=0.2, lw=0, label="95 % CI over the episodes"
            )
    if aligned:
        stacked = np.stack([mean for _, mean, _ in curves])
        rows = [mean_ci(column) if np.all(np.isfinite(column)) else (math.nan,) * 3 for column in stacked.T]
        center, low, high = (np.array(values) for values in zip(*rows))
        steps = curves[0][0]
        ax.plot(steps, sign * center, color="black", lw=2.0, label=f"mean of {len(curves)} runs")
        ax.fill_between(
            steps, sign * low, sign * high, color="black", alpha=0.15, lw=0, label="95 % t CI over the runs"
        )
    if log:
        ax.set_yscale("log")
        ax.invert_yaxis()  # better (a smaller cost) upwards
        narrow = np.log10(finite.min() / finite.max()) < 0.5  # within half a decade: label every minor tick too
        ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_minor_locator(LogLocator(subs=np.arange(1.0, 10.0)))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{-v:.3g}"))
        ax.yaxis.set_minor_formatter(FuncFormatter(lambda v, _: f"{-v:.3g}" if narrow else ""))
        ylabel = f"{ylabel}, log scale"
    ax.set_xlabel("env steps")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    return fig


def attitude_frames(trajectory: Trajectory, stride: int = 5, caption: str = "") -> tuple[np.ndarray, float]:
    """Episode 0 of `trajectory` (up to its first termination) as (N, H, W, 3) uint8 frames, every `stride`-th
    step, and the frame rate that plays them in real time; `caption` is written at the foot of every frame."""
    from quadsim_jax.render import AttitudeRenderer, render_trajectory

    traj = _episode(trajectory)
    end = _end(traj)
    stop = len(traj.time) if end is None else end + 1
    finite = np.all(np.isfinite(traj.x[:stop]), axis=1)
    if not finite.all():
        stop = max(1, int(np.argmin(finite)))
    renderer = AttitudeRenderer(caption=caption)
    frames = render_trajectory(
        traj.x[:stop], traj.reference[:stop], traj.time[:stop], traj.torque[: stop - 1], stride, renderer
    )
    return frames, 1.0 / (int(stride) * float(traj.time[1] - traj.time[0]))


def attitude_gif(
    trajectory: Trajectory, path: str | os.PathLike, fps: float | None = None, stride: int = 5, caption: str = ""
) -> str:
    """`attitude_frames` as an animated GIF at `path`, at `fps` (default: real time); returns the path."""
    from quadsim_jax.render import save_gif

    frames, real_time = attitude_frames(trajectory, stride, caption)
    path = os.fspath(path)
    save_gif(frames, path, real_time if fps is None else fps)
    return path
