"""Offscreen renderer of quadcopter attitude frames: NumPy states in, (H, W, 3) uint8 RGB images out, drawn on
one reused matplotlib `Figure` with an Agg canvas (no pyplot, no global backend) by blitting only the moving
artists over a cached background. The quadcopter is seen by a fixed oblique orthographic camera in the paper's
earth frame (NED: x north, y east, z down), posed by the body-to-earth rotation R = Rz(psi) Ry(theta) Rx(phi)
of section II.A; its arms lie on the body x- and y-axes (the paper's modelling assumption, and the geometry of
its mixing U1 = db(w4^2 - w2^2), U2 = db(w1^2 - w3^2)), so rotor 1 is at +x, 2 at +y, 3 at -x and 4 at -y;
rotors 1 and 3 spin counter-clockwise seen from above and 2 and 4 clockwise, the spins whose reaction torques
give U3 = k(w1^2 + w3^2 - w2^2 - w4^2). A faint ghost shows the reference attitude, and a text block gives the
time, the wrapped angle errors (reference - x) and the torques."""

from __future__ import annotations

import jax
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.figure import Figure

from quadsim_jax import dynamics
from quadsim_jax.render._glyphs import GlyphAtlas

ROTOR_DIRECTIONS = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
SPIN = np.array([-1.0, 1.0, -1.0, 1.0])
AXIS_COLORS = ((0.85, 0.1, 0.1), (0.1, 0.65, 0.1), (0.1, 0.25, 0.9))

_CIRCLE_POINTS = 33
_ARC_POINTS = 17
_BACKGROUND = (1.0, 1.0, 1.0)
_ARM_COLOR = (0.2, 0.2, 0.2)
_ROTOR_COLOR = (0.25, 0.3, 0.4)
_SPIN_COLOR = (0.85, 0.45, 0.0)
_GHOST_MIX = 0.78
# Jitted: two small programs compiled once, not every operation of them on its first call.
_rotation = jax.jit(dynamics.rotation_matrix)
_wrap = jax.jit(dynamics.wrap_angle)


def rotation_matrix(phi: float, theta: float, psi: float) -> np.ndarray:
    """(3, 3) float64 body-to-earth rotation of the paper's section II.A (`quadsim_jax.dynamics`)."""
    return np.asarray(_rotation(float(phi), float(theta), float(psi)), np.float64)


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi) (`quadsim_jax.dynamics.wrap_angle`)."""
    return np.asarray(_wrap(np.asarray(angle)), np.float64)


def camera_basis(azimuth: float, elevation: float) -> np.ndarray:
    """(3, 3) rows: screen-right, screen-up and towards-viewer unit vectors in earth (NED) coordinates."""
    towards = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), -np.sin(elevation)])
    right = np.cross([0.0, 0.0, -1.0], towards)
    right /= np.linalg.norm(right)
    return np.stack([right, np.cross(towards, right), towards])


def _mix(color, amount: float) -> tuple[float, float, float]:
    """`color` blended towards the background by `amount` in [0, 1]."""
    return tuple(float(c + (b - c) * amount) for c, b in zip(color, _BACKGROUND))


class AttitudeRenderer:
    """Renders attitude frames on one reused offscreen matplotlib figure."""

    def __init__(
        self,
        width: int = 480,
        height: int = 360,
        arm: float = 0.243,
        rotor_radius: float | None = None,
        axis_length: float | None = None,
        arm_angle: float = 0.0,
        azimuth: float = np.deg2rad(-170.0),
        elevation: float = np.deg2rad(40.0),
        w_max: float = 494.27,
        dpi: int = 100,
        caption: str = "",
    ):
        """Builds figure, artists and cached background; `arm_angle` turns the arms about body z (rad, m);
        `caption` is a line at the foot of every frame (what the episode is).

        The default camera sees the rotor plane at 20 degrees or more at level, at the paper's initial roll of pi/4
        and at its reference (1, 1, 1) rad: never edge-on in the paper's test."""
        self.width, self.height = int(width), int(height)
        self.arm = float(arm)
        self.rotor_radius = 0.42 * self.arm if rotor_radius is None else float(rotor_radius)
        self.axis_length = 1.7 * self.arm if axis_length is None else float(axis_length)
        self.w_max = float(w_max)
        self.caption = str(caption)
        self.camera = camera_basis(azimuth, elevation)
        c, s = np.cos(arm_angle), np.sin(arm_angle)
        turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self.rotor_centers = self.arm * ROTOR_DIRECTIONS @ turn.T
        diagonal = np.array([[1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, np.sqrt(2.0)]]) / np.sqrt(2.0)
        self._label_points = self.rotor_centers + 1.3 * self.rotor_radius * ROTOR_DIRECTIONS @ (turn @ diagonal).T
        angles = np.linspace(0.0, 2.0 * np.pi, _CIRCLE_POINTS)
        circle = np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], axis=-1)
        self._discs = self.rotor_centers[:, None, :] + self.rotor_radius * circle[None]
        self._arcs, self._heads = self._spin_marks()
        half_height = 1.12 * max(self.arm + self.rotor_radius, self.axis_length)
        half_width = half_height * self.width / self.height
        self.center_2d = np.array([0.25 * half_width, -0.08 * half_height])
        self.xlim = (-half_width, half_width)
        self.ylim = (-half_height, half_height)

        self.figure = Figure(figsize=(self.width / dpi, self.height / dpi), dpi=dpi, facecolor=_BACKGROUND)
        self.canvas = FigureCanvasAgg(self.figure)
        ax = self.figure.add_axes((0.0, 0.0, 1.0, 1.0))
        ax.set_axis_off()
        ax.set_xlim(*self.xlim)
        ax.set_ylim(*self.ylim)
        self.axes = ax
        ground = self.project(1.35 * (self.arm + self.rotor_radius) * circle)
        ax.plot(ground[:, 0], ground[:, 1], color=(0.82, 0.82, 0.82), lw=1.0, ls=(0, (4, 3)))
        north = self.project(np.array([[0.0, 0.0, 0.0], [1.35 * (self.arm + self.rotor_radius), 0.0, 0.0]]))
        ax.plot(north[:, 0], north[:, 1], color=(0.82, 0.82, 0.82), lw=1.0)
        ax.text(north[1, 0], north[1, 1], " N", color=(0.6, 0.6, 0.6), fontsize=8, va="center")
        ax.text(  # top right: the caption takes the foot of the frame
            0.985,
            0.985,
            "body axes: x red, y green, z blue (NED)\nfaint: reference attitude",
            transform=ax.transAxes,
            ha="right",
            va="top",
            fontsize=7,
            color=(0.45, 0.45, 0.45),
        )

        self._ghost_lines = LineCollection([], animated=True, capstyle="round", joinstyle="round")
        self._discs_fill = PolyCollection([], animated=True, edgecolors="none")
        self._lines = LineCollection([], animated=True, capstyle="round", joinstyle="round")
        for artist in (self._ghost_lines, self._discs_fill, self._lines):
            ax.add_collection(artist, autolim=False)
        self._atlas = GlyphAtlas(8.0, dpi)
        self._text_origin = (round(0.015 * self.height) + 2, round(0.015 * self.width) + 2)
        self._text_color = np.array([25.0, 25.0, 25.0], dtype=np.float32)
        self._label_color = np.array([90.0, 90.0, 110.0], dtype=np.float32)
        self._ghost_style = self._styles(ghost=True)
        self._style = self._styles(ghost=False)
        self.canvas.draw()
        self._background = self.canvas.copy_from_bbox(self.figure.bbox)

    def _spin_marks(self) -> tuple[np.ndarray, np.ndarray]:
        """(4, n, 3) spin arcs and (4, 3, 3) arrowheads in the body frame, turning as each rotor spins."""
        radius = 0.68 * self.rotor_radius
        sweep = np.linspace(0.0, 1.3 * np.pi, _ARC_POINTS)
        arcs, heads = [], []
        for center, spin in zip(self.rotor_centers, SPIN):
            angle = 0.35 * np.pi + spin * sweep
            arcs.append(center + radius * np.stack([np.cos(angle), np.sin(angle), 0.0 * angle], axis=-1))
            end = angle[-1]
            tip = center + radius * np.array([np.cos(end), np.sin(end), 0.0])
            tangent = spin * np.array([-np.sin(end), np.cos(end), 0.0])
            outward = np.array([np.cos(end), np.sin(end), 0.0])
            size = 0.32 * self.rotor_radius
            back = tip - size * tangent
            heads.append(np.stack([back + 0.55 * size * outward, tip, back - 0.55 * size * outward]))
        return np.array(arcs), np.array(heads)

    def _styles(self, ghost: bool) -> dict[str, np.ndarray]:
        """Per-polyline colours and widths, in the order `_polylines` returns them."""
        amount = _GHOST_MIX if ghost else 0.0
        colors = (
            [_mix(_ARM_COLOR, amount)] * 4
            + [_mix(_ROTOR_COLOR, amount)] * 4
            + [_mix(_SPIN_COLOR, amount)] * 8
            + [_mix(c, amount) for c in AXIS_COLORS]
        )
        widths = [5.0] * 4 + [1.2] * 4 + [1.3] * 8 + [2.2] * 3
        if ghost:
            widths = [0.8 * w for w in widths]
        rgba = np.ones((len(colors), 4))
        rgba[:, :3] = colors
        return {"colors": rgba, "widths": np.array(widths)}

    def _polylines(self, rotation: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        """Screen polylines of arms, rotor rims, spin marks and body axes, and the depth of each."""
        origin = np.zeros((1, 3))
        arms = [np.concatenate([origin, c[None]]) for c in self.rotor_centers]
        axes = [np.concatenate([origin, self.axis_length * e[None]]) for e in np.eye(3)]
        body = arms + list(self._discs) + list(self._arcs) + list(self._heads) + axes
        sizes = [len(p) for p in body]
        world = np.concatenate(body) @ rotation.T
        view = world @ self.camera.T
        screen = view[:, :2] + self.center_2d
        splits = np.cumsum(sizes)[:-1]
        depth = np.array([d.mean() for d in np.split(view[:, 2], splits)])
        return np.split(screen, splits), depth

    def project(self, points: np.ndarray) -> np.ndarray:
        """(N, 2) screen (data) coordinates of (N, 3) earth-frame points relative to the drone's centre."""
        return np.asarray(points, dtype=np.float64) @ self.camera[:2].T + self.center_2d

    def body_axes_2d(self, phi: float, theta: float, psi: float) -> np.ndarray:
        """(3, 2) screen coordinates of the tips of the body x, y and z axes at attitude (phi, theta, psi)."""
        return self.project(self.axis_length * rotation_matrix(phi, theta, psi).T)

    def rotors_2d(self, phi: float, theta: float, psi: float) -> tuple[np.ndarray, np.ndarray]:
        """Screen coordinates of the rotor centres (4, 2) and of their spin arcs (4, n, 2), tail to head."""
        rotation = rotation_matrix(phi, theta, psi)
        return self.project(self.rotor_centers @ rotation.T), self.project(self._arcs @ rotation.T)

    def to_pixels(self, points_2d: np.ndarray) -> np.ndarray:
        """(N, 2) pixel (column, row) positions of (N, 2) screen coordinates, row 0 at the top."""
        p = np.atleast_2d(np.asarray(points_2d, dtype=np.float64))
        col = (p[:, 0] - self.xlim[0]) / (self.xlim[1] - self.xlim[0]) * self.width
        row = (self.ylim[1] - p[:, 1]) / (self.ylim[1] - self.ylim[0]) * self.height
        return np.stack([col, row], axis=-1)

    def _set_drone(self, collection: LineCollection, rotation: np.ndarray, style: dict[str, np.ndarray]):
        """Poses one quadcopter's polylines, drawn far to near with the body axes on top."""
        lines, depth = self._polylines(rotation)
        order = np.concatenate([np.argsort(depth[:-3], kind="stable"), np.arange(len(depth) - 3, len(depth))])
        collection.set_segments([lines[i] for i in order])
        collection.set_color(style["colors"][order])
        collection.set_linewidth(style["widths"][order])
        return lines

    def frame(
        self,
        x: np.ndarray,
        reference: np.ndarray,
        time: float,
        torque: np.ndarray,
        spin: np.ndarray | None = None,
    ) -> np.ndarray:
        """(H, W, 3) uint8 RGB image of `x` with a ghost at `reference`; `spin`: (4,) rotor speeds, rad/s."""
        x = np.asarray(x, dtype=np.float64)
        reference = np.asarray(reference, dtype=np.float64)
        torque = np.asarray(torque, dtype=np.float64).reshape(3)
        rotation = rotation_matrix(*x[0::2])
        self._set_drone(self._ghost_lines, rotation_matrix(*reference[0::2]), self._ghost_style)
        lines = self._set_drone(self._lines, rotation, self._style)
        self._discs_fill.set_verts(lines[4:8])
        level = np.full(4, 0.35) if spin is None else np.clip(np.asarray(spin, dtype=np.float64) / self.w_max, 0, 1)
        fill = np.empty((4, 4))
        fill[:, :3] = _ROTOR_COLOR
        fill[:, 3] = 0.06 + 0.5 * level
        self._discs_fill.set_facecolor(fill)
        error = wrap_angle(reference[0::2] - x[0::2])
        text = (
            f"t      {float(time):8.3f} s\n"
            f"e_phi  {error[0]:+8.4f} rad\n"
            f"e_th   {error[1]:+8.4f} rad\n"
            f"e_psi  {error[2]:+8.4f} rad\n"
            f"U1     {torque[0]:+8.4f} N m\n"
            f"U2     {torque[1]:+8.4f} N m\n"
            f"U3     {torque[2]:+8.4f} N m"
        )
        if spin is not None:
            text += "\nw " + " ".join(f"{w:4.0f}" for w in np.asarray(spin, dtype=np.float64)) + " rad/s"
        self.canvas.restore_region(self._background)
        for artist in (self._ghost_lines, self._discs_fill, self._lines):
            self.axes.draw_artist(artist)
        image = np.array(self.canvas.buffer_rgba())[..., :3]
        self._draw_text(image, text.split("\n"))
        if self.caption:
            glyph_h = self._atlas.glyphs.shape[1]
            self._draw_text(image, [self.caption], (self.height - glyph_h - self._text_origin[0], self._text_origin[1]))
        self._draw_labels(image, rotation)
        return image

    def _draw_labels(self, image: np.ndarray, rotation: np.ndarray) -> None:
        """Composites the rotor numbers 1 to 4 just outside each rotor rim."""
        centers = self.to_pixels(self.project(self._label_points @ rotation.T))
        glyph_h, glyph_w = self._atlas.glyphs.shape[1:]
        for number, (col, row) in enumerate(centers, start=1):
            alpha = self._atlas.glyphs[self._atlas.index[str(number)]]
            top, left = (
                round(row - glyph_h / 2),
                round(col - self._atlas.left - self._atlas.advance / 2),
            )
            if top < 0 or left < 0 or top + glyph_h > self.height or left + glyph_w > self.width:
                continue
            region = image[top : top + glyph_h, left : left + glyph_w].astype(np.float32)
            region += alpha[..., None] * (self._label_color - region)
            image[top : top + glyph_h, left : left + glyph_w] = np.rint(region).astype(np.uint8)

    def _draw_text(self, image: np.ndarray, lines: list[str], origin: tuple[int, int] | None = None) -> None:
        """Composites text lines into `image` in place at `origin` (row, column; default the top-left one)."""
        alpha = self._atlas.coverage(lines)
        top, left = self._text_origin if origin is None else origin
        alpha = alpha[: max(self.height - top, 0), : max(self.width - left, 0)]
        rows, cols = alpha.shape
        region = image[top : top + rows, left : left + cols].astype(np.float32)
        a = alpha[..., None]
        region += a * (self._text_color - region)
        image[top : top + rows, left : left + cols] = np.rint(region).astype(np.uint8)
