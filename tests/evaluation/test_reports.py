"""Table headers, figures (axes, titles, line styles, termination marks), training curves and the episode GIF."""

import csv

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.text import Text
from PIL import Image

from quadsim_jax import evaluation
from quadsim_jax.evaluation import metrics
from tests.evaluation.synthetic import DT, synthetic
from train.run_evaluation import VALIDATION_CURVE_LABEL


def _result(trajectory):
    values = {k: np.asarray(v) for k, v in metrics.episode_metrics(trajectory).items()}
    return evaluation.EvalResult(trajectory, values, evaluation.summarize(values))


@pytest.fixture(scope="module")
def results():
    """A settling policy and one that diverges at step 50 (t = 1.02 s), on two variants."""
    return {
        name: {v: _result(synthetic(end)) for v in ("linear-deterministic", "nonlinear-stochastic")}
        for name, end in (("lag", None), ("runaway", 50))
    }


def test_markdown_has_the_header_and_definitions(results, tmp_path):
    md_path, csv_path = evaluation.write_tables(results, str(tmp_path), "t")
    with open(md_path) as f:
        text = f.read()
    assert text.startswith("# Step-response metrics\n")
    assert "x0 = [pi/4, 0, 0, 0, 0, 0], reference [1, 0, 1, 0, 1, 0], 5 s" in text
    for term in ("**rise time**", "**settling time**", "±2 %", "**overshoot**", "**peak time**"):
        assert term in text, term
    for term in ("**steady-state error**", "**total reward**", "**computation time**", "**terminated fraction**"):
        assert term in text, term
    assert text.index("| rise time (s) |") < text.index("| φ (roll): rise time (s) |")
    assert "| rise time (s) | " in text and "| diverged |" in text
    with open(csv_path) as f:
        rows = list(csv.DictReader(f))
    keys = {r["metric"] for r in rows}
    assert {"rise_time_phi", "overshoot_psi", "settled_theta_fraction", "terminated_fraction"} <= keys
    assert len(rows) == 2 * 2 * len(keys)


def test_custom_title_and_robust_default_description(results, tmp_path):
    text = evaluation.markdown(results, title="PPO", description="Ten seeds.")
    assert text.startswith("# PPO\n\nTen seeds.\n")
    batch = jax.tree.map(lambda a: jnp.stack([a] * 4), synthetic())
    text = evaluation.markdown({"lag": {"linear-deterministic": _result(batch)}})
    assert "robust battery: 4 episodes per variant" in text


def _policy_lines(ax, labels):
    return {line.get_label(): line for line in ax.get_lines() if line.get_label() in labels}


def test_step_response_figure_grid_styles_and_termination_mark(results):
    trajectories = {name: per["linear-deterministic"].trajectory for name, per in results.items()}
    fig = evaluation.step_response_figure(trajectories, "linear deterministic, paper's test")
    assert isinstance(fig, Figure) and len(fig.axes) == 9
    assert fig.get_suptitle() == "linear deterministic, paper's test"
    for ax in fig.axes:
        lines = _policy_lines(ax, {"lag", "runaway"})
        assert lines["lag"].get_linestyle() != lines["runaway"].get_linestyle()
        # Termination at step index 50 is the state at index 51, t = 1.02 s: the line stops there.
        assert max(lines["runaway"].get_xdata()) == pytest.approx(51 * DT)
        assert max(lines["lag"].get_xdata()) == pytest.approx(250 * DT)
        marks = [line for line in ax.get_lines() if line.get_marker() == "x"]
        assert len(marks) == 1 and marks[0].get_xdata()[0] == pytest.approx(51 * DT)
        assert any(line.get_linestyle() == ":" for line in ax.get_lines())
    angle = fig.axes[0]
    assert "reference" in [line.get_label() for line in angle.get_lines()]
    band = angle.patches[0]
    # phi steps 1 - pi/4 towards 1: the band is 1 +- 2 % of that.
    half = 0.02 * (1 - np.pi / 4)
    assert (band.get_y(), band.get_y() + band.get_height()) == pytest.approx((1 - half, 1 + half))


def test_response_figure_styles_and_test_title(results):
    trajectories = {name: {v: r.trajectory for v, r in per.items()} for name, per in results.items()}
    fig = evaluation.response_figure(trajectories)
    assert len(fig.axes) == 4 and "paper's step test" in fig.get_suptitle()
    lines = _policy_lines(fig.axes[0], {"lag", "runaway"})
    assert lines["lag"].get_linestyle() != lines["runaway"].get_linestyle()
    assert lines["lag"].get_color() != lines["runaway"].get_color()
    assert any(line.get_marker() == "x" for line in fig.axes[0].get_lines())


def _figures(results):
    yield evaluation.step_response_figure(
        {name: per["linear-deterministic"].trajectory for name, per in results.items()}, "a step response"
    )
    yield evaluation.response_figure({name: {v: r.trajectory for v, r in per.items()} for name, per in results.items()})
    histories = [_history([-100.0, -2.3, -1.5, -0.96], [float("nan"), 0.1, 0.1, 0.05])]
    yield evaluation.training_curve_figure(histories, ["seed 0"], "PPO", VALIDATION_CURVE_LABEL.format(episodes=32))


def test_every_text_of_the_figures_lies_inside_them_and_clear_of_the_other_axes(results):
    for fig in _figures(results):
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        renderer = canvas.get_renderer()
        boxes = [(text.get_text(), text, None) for text in fig.texts]  # the suptitle
        for ax in fig.axes:
            boxes += [(f"{ax.get_title()!r}'s axis", axis, ax) for axis in (ax.xaxis, ax.yaxis)]
            boxes += [(f"title {ax.get_title()!r}", ax.title, ax)] if ax.get_title() else []
        assert len(boxes) > 2 * len(fig.axes)
        for name, part, owner in boxes:
            box = part.get_tightbbox(renderer) if not isinstance(part, Text) else part.get_window_extent(renderer)
            if box is None:  # an axis drawing nothing
                continue
            inside = fig.bbox.x0 - 1 <= box.x0 and box.x1 <= fig.bbox.x1 + 1
            assert inside and fig.bbox.y0 - 1 <= box.y0 and box.y1 <= fig.bbox.y1 + 1, name
            assert not any(box.overlaps(ax.bbox) for ax in fig.axes if ax is not owner), name


def _history(means, halves):
    return [{"env_steps": 1000 * i, "eval_mean": m, "eval_ci95": h} for i, (m, h) in enumerate(zip(means, halves))]


def test_training_curve_reads_first_and_last_evaluations_on_a_log_cost_scale():
    fig = evaluation.training_curve_figure([_history([-100.0, -2.3, -1.5, -0.96], [0.0, 0.1, 0.1, 0.05])], ["s"], "PPO")
    ax = fig.axes[0]
    lo, hi = ax.get_ylim()
    assert ax.get_yscale() == "log" and lo > hi  # the cost (-reward), smaller (better) upwards
    assert hi <= 0.96 - 0.05 and lo >= 100.0  # every point and band inside: -100 at the foot, -0.96 at the top
    np.testing.assert_allclose(ax.get_lines()[0].get_ydata(), [100.0, 2.3, 1.5, 0.96])
    assert ax.yaxis.get_major_formatter()(10.0, 0) == "-10"  # ticks read as rewards
    (band,) = ax.collections
    assert band.get_label() == "95 % CI over the episodes" and ax.get_ylabel().endswith("log scale")


def test_training_curve_of_several_runs_draws_their_mean_and_t_interval():
    histories = [_history([-9.0, -2.0, -1.2], [0.5] * 3), _history([-7.0, -3.0, -1.0], [0.5] * 3)]
    histories.append(_history([-8.0, -2.6, -1.1], [0.5] * 3))
    fig = evaluation.training_curve_figure(histories, ["seed 0", "seed 1", "seed 2"], "PPO")
    ax = fig.axes[0]
    (band,) = ax.collections  # no per-run bands: only the mean's, over the runs
    assert band.get_label() == "95 % t CI over the runs"
    mean_line = next(line for line in ax.get_lines() if line.get_label() == "mean of 3 runs")
    np.testing.assert_allclose(mean_line.get_ydata(), [8.0, 2.5333333, 1.1], rtol=1e-6)
    last = np.array([1.2, 1.0, 1.1])
    half = scipy.stats.t.ppf(0.975, 2) * last.std(ddof=1) / np.sqrt(3)
    ys = band.get_paths()[0].vertices[:, 1]
    assert np.isclose(ys, 1.1 - half).any() and np.isclose(ys, 1.1 + half).any()


def test_training_curve_of_positive_rewards_keeps_a_linear_scale():
    fig = evaluation.training_curve_figure([_history([-3.0, 2.3, 4.0], [0.0] * 3)], ["seed 0"], "PPO", "reward")
    ax = fig.axes[0]
    assert ax.get_yscale() == "linear" and ax.get_ylim()[0] < -3.0 and ax.get_ylabel() == "reward"


def test_attitude_gif_frames_and_real_time_rate(tmp_path):
    path = evaluation.attitude_gif(synthetic(), tmp_path / "gif" / "episode.gif")
    with Image.open(path) as image:
        # 251 states, every 5th: 51 frames, each 5 * 0.02 s = 100 ms.
        assert image.n_frames == 51 and image.info["duration"] == 100
    batch = jax.tree.map(lambda a: jnp.stack([a, a]), synthetic(terminate_at=19))
    path = evaluation.attitude_gif(batch, tmp_path / "cut.gif", fps=10, stride=2)
    with Image.open(path) as image:
        # Up to the terminating state, index 20: states 0, 2, ..., 20.
        assert image.n_frames == 11
