"""The attitude renderer against the paper's rotation matrix and mixing, and plain image and file facts."""

import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from quadsim_jax import render
from quadsim_jax.render import AttitudeRenderer, render_trajectory, save_gif, show
from quadsim_jax.render import output as render_output

ANGLES = [
    (0.0, 0.0, 0.0),
    (0.5, 0.0, 0.0),
    (0.0, -0.4, 0.0),
    (0.0, 0.0, 1.2),
    (0.3, -0.7, 2.5),
    (-1.1, 0.6, -2.9),
]


def paper_rotation(phi, theta, psi):
    """R = Rz(psi) Ry(theta) Rx(phi), body to earth, written out from elementary rotations."""
    rx = np.array([[1, 0, 0], [0, np.cos(phi), -np.sin(phi)], [0, np.sin(phi), np.cos(phi)]])
    ry = np.array([[np.cos(theta), 0, np.sin(theta)], [0, 1, 0], [-np.sin(theta), 0, np.cos(theta)]])
    rz = np.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
    return rz @ ry @ rx


def state(phi=0.0, theta=0.0, psi=0.0):
    return np.array([phi, 0.0, theta, 0.0, psi, 0.0])


@pytest.fixture(scope="module")
def renderer():
    return AttitudeRenderer()


def test_paper_rotation_matches_section_2a_entries():
    phi, theta, psi = 0.3, -0.7, 2.5
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    r = paper_rotation(phi, theta, psi)
    assert r[0, 0] == pytest.approx(cp * ct)
    assert r[0, 1] == pytest.approx(cp * st * sf - sp * cf)
    assert r[1, 2] == pytest.approx(sp * st * cf - cp * sf)
    assert r[2, 0] == pytest.approx(-st)
    assert r[2, 1] == pytest.approx(ct * sf)
    np.testing.assert_allclose(render.rotation_matrix(phi, theta, psi), r, atol=1e-6)


def test_frame_shape_and_dtype(renderer):
    image = renderer.frame(state(0.1), state(), 0.0, np.zeros(3))
    assert image.shape == (360, 480, 3) and image.dtype == np.uint8
    small = AttitudeRenderer(width=200, height=150).frame(state(0.1), state(), 0.0, np.zeros(3))
    assert small.shape == (150, 200, 3) and small.dtype == np.uint8


def test_frame_is_deterministic_and_follows_the_attitude(renderer):
    args = (state(0.2, -0.1, 0.4), state(0.1, 0.0, 0.0), 1.5, np.array([0.1, -0.05, 0.01]))
    first = renderer.frame(*args)
    renderer.frame(state(-1.0, 0.5, 2.0), state(), 3.0, np.ones(3))
    np.testing.assert_array_equal(renderer.frame(*args), first)
    np.testing.assert_array_equal(AttitudeRenderer().frame(*args), first)
    other = renderer.frame(state(0.6, -0.1, 0.4), *args[1:])
    assert np.any(other != first)


def test_roll_changes_only_the_drone_region(renderer):
    level = renderer.frame(state(0.0), state(0.0), 1.0, np.zeros(3))
    rolled = renderer.frame(state(0.5), state(0.5), 1.0, np.zeros(3))
    changed = np.any(level != rolled, axis=-1)
    assert changed.sum() > 500
    arm, reach = renderer.arm, 1.45 * renderer.rotor_radius
    ring = reach * np.array([[np.cos(a), np.sin(a), 0.0] for a in np.linspace(0, 2 * np.pi, 16)])
    rotors = np.array([[arm, 0, 0], [0, arm, 0], [-arm, 0, 0], [0, -arm, 0]])
    body = np.concatenate([(rotors[:, None] + ring[None]).reshape(-1, 3), renderer.axis_length * np.eye(3)])
    points = np.concatenate([body @ paper_rotation(phi, 0, 0).T for phi in (0.0, 0.5)])
    pixels = renderer.to_pixels(renderer.project(points))
    (col0, row0), (col1, row1) = pixels.min(axis=0) - 12, pixels.max(axis=0) + 12
    rows, cols = np.nonzero(changed)
    assert rows.min() >= row0 and rows.max() <= row1 and cols.min() >= col0 and cols.max() <= col1


def test_projection_is_orthographic_with_up_on_screen(renderer):
    origin = renderer.project(np.zeros((1, 3)))[0]
    basis = renderer.project(np.eye(3)) - origin
    np.testing.assert_allclose(basis.T @ basis, np.eye(2), atol=1e-12)
    up = renderer.project(np.array([[0.0, 0.0, -1.0]]))[0] - origin
    assert up[1] > 0.5 and abs(up[0]) < 1e-12


@pytest.mark.parametrize("angles", ANGLES)
def test_body_axes_follow_the_paper_rotation(renderer, angles):
    tips = renderer.body_axes_2d(*angles)
    expected = renderer.project(renderer.axis_length * paper_rotation(*angles).T)
    np.testing.assert_allclose(tips, expected, atol=1e-6)


def test_yaw_quarter_turn_maps_x_onto_y(renderer):
    center = renderer.project(np.zeros((1, 3)))[0]
    level = renderer.body_axes_2d(0.0, 0.0, 0.0)
    yawed = renderer.body_axes_2d(0.0, 0.0, np.pi / 2)
    np.testing.assert_allclose(yawed[0], level[1], atol=1e-6)
    np.testing.assert_allclose(yawed[1] - center, -(level[0] - center), atol=1e-6)
    np.testing.assert_allclose(yawed[2], level[2], atol=1e-6)


@pytest.mark.parametrize("angles", ANGLES)
def test_axis_colours_are_drawn_where_the_axes_project(renderer, angles):
    image = renderer.frame(state(*angles), state(*angles), 0.0, np.zeros(3)).astype(int)
    axes = renderer.axis_length * paper_rotation(*angles).T
    for i, channel in enumerate((0, 1, 2)):
        if (
            np.linalg.norm(renderer.project(axes[i : i + 1])[0] - renderer.project(np.zeros((1, 3)))[0])
            < 0.5 * renderer.axis_length
        ):
            continue
        col, row = np.rint(renderer.to_pixels(renderer.project(0.93 * axes[i : i + 1]))[0]).astype(int)
        patch = image[row - 2 : row + 3, col - 2 : col + 3].reshape(-1, 3)
        others = np.delete(patch, channel, axis=1)
        assert np.any((patch[:, channel] > 120) & (others.max(axis=1) < patch[:, channel] - 60)), (angles, i)


def test_level_z_axis_points_down_the_image(renderer):
    image = renderer.frame(state(), state(), 0.0, np.zeros(3)).astype(int)
    blue = (image[..., 2] > 150) & (image[..., 0] < 90) & (image[..., 1] < 120)
    center_row = renderer.to_pixels(renderer.project(np.zeros((1, 3))))[0, 1]
    assert blue.sum() > 50 and np.nonzero(blue)[0].mean() > center_row + 20


def test_rotor_layout_reproduces_the_paper_mixing():
    renderer = AttitudeRenderer(arm=0.243)
    b, d = 3.7102e-5, 0.243
    paper_u12 = d * b * np.array([[0, -1, 0, 1], [1, 0, -1, 0]])
    thrust = np.array([0.0, 0.0, -b])
    moments = np.array([np.cross(r, thrust)[:2] for r in renderer.rotor_centers]).T
    np.testing.assert_allclose(moments, paper_u12, atol=1e-15)
    paper_u3_signs = np.array([1, -1, 1, -1])
    np.testing.assert_array_equal(-render.SPIN, paper_u3_signs)


@pytest.mark.parametrize("phi, seen_from_above", [(0.0, True), (np.pi, False)])
def test_spin_arcs_turn_as_the_rotors_spin(renderer, phi, seen_from_above):
    centers, arcs = renderer.rotors_2d(phi, 0.0, 0.0)
    for center, arc, counter_clockwise_from_above in zip(centers, arcs, [True, False, True, False]):
        v = arc - center
        winding = np.sum(v[:-1, 0] * v[1:, 1] - v[:-1, 1] * v[1:, 0])
        assert (winding > 0) == (counter_clockwise_from_above == seen_from_above)


def test_text_reports_wrapped_errors(renderer):
    near = renderer.frame(state(np.pi - 0.05), state(-np.pi + 0.05), 0.0, np.zeros(3))
    same = renderer.frame(state(-0.1), state(0.0), 0.0, np.zeros(3))
    wrapped = render.wrap_angle(np.array([-2 * np.pi + 0.1, np.pi, -np.pi, 0.1 + 4 * np.pi]))
    np.testing.assert_allclose(wrapped, [0.1, -np.pi, -np.pi, 0.1], atol=1e-6)
    text = (slice(0, 110), slice(0, 200))
    np.testing.assert_array_equal(near[text], same[text])


def episode(steps=6):
    t = np.arange(steps + 1) * 0.02
    x = np.stack([state(0.1 * k, -0.05 * k, 0.2 * k) for k in range(steps + 1)])
    reference = np.tile(state(0.3, -0.2, 0.5), (steps + 1, 1))
    torque = np.stack([[0.01 * k, -0.02 * k, 0.003] for k in range(1, steps + 1)])
    return x, reference, t, torque


def test_render_trajectory_pads_torque_and_strides(renderer):
    x, reference, t, torque = episode()
    frames = render_trajectory(x, reference, t, torque, renderer=renderer)
    assert frames.shape == (7, 360, 480, 3) and frames.dtype == np.uint8
    np.testing.assert_array_equal(frames[0], renderer.frame(x[0], reference[0], t[0], np.zeros(3)))
    np.testing.assert_array_equal(frames[4], renderer.frame(x[4], reference[4], t[4], torque[3]))
    strided = render_trajectory(x, reference, t, torque, stride=3, renderer=renderer)
    assert len(strided) == 3
    np.testing.assert_array_equal(strided[2], frames[6])
    with pytest.raises(ValueError, match="torque"):
        render_trajectory(x, reference, t, torque[:-1], renderer=renderer)


def test_save_gif_writes_every_frame(tmp_path, renderer):
    x, reference, t, torque = episode(4)
    frames = render_trajectory(x, reference, t, torque, renderer=AttitudeRenderer(width=160, height=120))
    path = tmp_path / "episode.gif"
    save_gif(frames, path, fps=20)
    with Image.open(path) as gif:
        assert gif.n_frames == 5
        assert gif.size == (160, 120)
        assert gif.info["duration"] == 50
        assert gif.info["loop"] == 0


def test_show_without_display_raises(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(render_output.sys, "platform", "linux")
    with pytest.raises(RuntimeError, match="no display.*rgb_array"):
        show(np.zeros((10, 10, 3), dtype=np.uint8))


def test_show_with_only_a_non_interactive_backend_raises(monkeypatch):
    import matplotlib

    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(render_output.sys, "platform", "linux")
    monkeypatch.setitem(matplotlib.rcParams, "backend", "agg")
    with pytest.raises(RuntimeError, match="not interactive"):
        show(np.zeros((10, 10, 3), dtype=np.uint8))


def test_rendering_leaves_matplotlib_global_state_alone():
    script = (
        "import sys, numpy as np, matplotlib\n"
        "from quadsim_jax.render import AttitudeRenderer\n"
        "AttitudeRenderer().frame(np.zeros(6), np.zeros(6), 0.0, np.zeros(3))\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
        "assert getattr(matplotlib.rcParams, '_get_backend_or_none', lambda: None)() is None\n"
    )
    environment = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    subprocess.run([sys.executable, "-c", script], check=True, env=environment, timeout=120)


def test_the_default_camera_never_sees_the_rotor_plane_edge_on_in_the_papers_test():
    from quadsim_jax.render.renderer import rotation_matrix

    renderer = AttitudeRenderer()
    for attitude in ((0.0, 0.0, 0.0), (np.pi / 4, 0.0, 0.0), (1.0, 1.0, 1.0)):  # level, x0, the reference
        body_z = rotation_matrix(*attitude)[:, 2]
        assert abs(renderer.camera[2] @ body_z) >= np.sin(np.deg2rad(20)), attitude


def test_a_caption_is_written_at_the_foot_of_every_frame():
    state = np.zeros(6)
    plain = AttitudeRenderer().frame(state, state, 0.0, np.zeros(3))
    captioned = AttitudeRenderer(caption="PPO seed 0, linear-deterministic").frame(state, state, 0.0, np.zeros(3))
    changed = np.any(plain != captioned, axis=-1)
    rows = np.flatnonzero(changed.any(axis=1))
    assert rows.size and rows.min() > 0.85 * plain.shape[0]  # only the foot changed
    assert np.flatnonzero(changed.any(axis=0)).min() < 0.1 * plain.shape[1]  # from the left edge


def test_the_caption_lies_on_empty_background_clear_of_the_legend():
    state = np.zeros(6)
    caption = "PPO seed 0 (final), paper's test, nonlinear-deterministic"
    plain = AttitudeRenderer().frame(state, state, 0.0, np.zeros(3))
    changed = np.any(plain != AttitudeRenderer(caption=caption).frame(state, state, 0.0, np.zeros(3)), axis=-1)
    rows, cols = np.flatnonzero(changed.any(axis=1)), np.flatnonzero(changed.any(axis=0))
    box = plain[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1]
    assert np.all(box == 255), "the caption overlaps something drawn at the foot of the frame"
