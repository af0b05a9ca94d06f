"""Monospace text for rendered frames: glyphs rasterised once by matplotlib, composited with NumPy."""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.transforms import IdentityTransform


class GlyphAtlas:
    """Monospace glyph coverage bitmaps rendered once by matplotlib, composited into frames with NumPy."""

    def __init__(self, fontsize: float, dpi: int):
        """Renders printable ASCII one glyph per cell at whole-pixel origins and crops a common cell."""
        chars = [chr(i) for i in range(32, 127)]
        spacing, height, base = (
            int(3 * fontsize * dpi / 72),
            int(3 * fontsize * dpi / 72),
            int(fontsize * dpi / 72),
        )
        figure = Figure(figsize=(len(chars) * spacing / dpi, height / dpi), dpi=dpi, facecolor="white")
        canvas = FigureCanvasAgg(figure)
        origin = spacing // 3
        for i, char in enumerate(chars):
            figure.text(
                i * spacing + origin,
                base,
                char,
                transform=IdentityTransform(),
                family="monospace",
                fontsize=fontsize,
                va="baseline",
                ha="left",
                color="black",
            )
        canvas.draw()
        coverage = 1.0 - np.asarray(canvas.buffer_rgba())[..., :3].min(axis=-1) / 255.0
        renderer = canvas.get_renderer()
        width = renderer.get_text_width_height_descent("0" * 10, figure.texts[0].get_fontproperties(), False)[0]
        self.advance = max(round(width / 10.0), 1)
        rows = np.nonzero(coverage.any(axis=1))[0]
        cells = coverage.reshape(height, len(chars), spacing).transpose(1, 0, 2)
        cols = np.nonzero(cells.any(axis=(0, 1)))[0]
        self.line = int(rows.max() - rows.min() + 2)
        self.left = int(cols.min() - origin)
        self.glyphs = cells[:, rows.min() : rows.max() + 1, cols.min() : cols.max() + 1].astype(np.float32)
        self.index = {char: i for i, char in enumerate(chars)}

    def coverage(self, lines: list[str]) -> np.ndarray:
        """(rows, cols) float32 coverage in [0, 1] of left-aligned text lines, origin at the first cell."""
        glyph_h, glyph_w = self.glyphs.shape[1:]
        cols = (max(len(line) for line in lines) - 1) * self.advance + glyph_w
        block = np.zeros((len(lines) * self.line, cols), dtype=np.float32)
        unknown = self.index["?"]
        for r, line in enumerate(lines):
            top = r * self.line
            for c, char in enumerate(line):
                if char == " ":
                    continue
                glyph = self.glyphs[self.index.get(char, unknown)]
                left = c * self.advance
                view = block[top : top + glyph_h, left : left + glyph_w]
                np.maximum(view, glyph, out=view)
        return block
