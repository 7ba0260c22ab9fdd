"""The heads-up display drawn onto each frame: time, selected model, its estimate, phi, least
clearance, contact status (the obstacles and the floor touched), active barrier rows (on the
quadrotor plant also each drone's tilt and which drones' rotors saturated); a contact adds a red
border and "CONTACT".

Text is drawn from a glyph cache: each character of the monospaced font is rendered once by PIL
into an alpha mask, and a line is the row of its characters' masks blended into the frame with
numpy (about 0.3 ms for the four lines at 640x480, where PIL drawing the text each frame took about
1.3 ms). The box behind the text is darkened in numpy. Only a contact frame's big stroked
"CONTACT" still goes through PIL, which is rare.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mj_transport.render.frames import Panel

__all__ = ["GlyphFont", "Overlay"]

FONT_FILE = "DejaVuSansMono-Bold.ttf"
TEXT_RGB = (235, 235, 235)
ALERT_RGB = (255, 90, 80)
LABEL_RGB = (255, 255, 255)
HUD_CHARS = 46  # the widest fixed-format HUD line (the quadrotor's tilt line; theta_j* has 42)
MIN_FONT_SIZE = 8  # [px] the HUD font shrinks no further to fit a narrow frame
CONTACT_PREFIX = "contact: "  # the HUD's status line, drawn in ALERT_RGB while a contact lasts


def _font_path() -> Path | None:
    """matplotlib's copy of DejaVu Sans Mono Bold, found without importing matplotlib."""
    spec = importlib.util.find_spec("matplotlib")
    for base in (spec.submodule_search_locations or []) if spec else []:
        path = Path(base) / "mpl-data" / "fonts" / "ttf" / FONT_FILE
        if path.is_file():
            return path
    return None


def _pil_font(size: int) -> Any:
    from PIL import ImageFont

    path = _font_path()
    if path is not None:
        try:
            return ImageFont.truetype(str(path), size)
        except OSError:
            pass
    return ImageFont.load_default()


class GlyphFont:
    """A font whose characters are rendered once into alpha masks of one cell width."""

    def __init__(self, size: int) -> None:
        self.pil = _pil_font(size)
        self.size = size
        ascent, descent = self.pil.getmetrics() if hasattr(self.pil, "getmetrics") else (size, size // 4)
        self.height = int(ascent + descent)
        self.cell = max(1, round(float(self.pil.getlength("M"))))
        self._glyphs: dict[str, NDArray[np.uint16]] = {}

    def glyph(self, c: str) -> NDArray[np.uint16]:
        """Alpha mask of character ``c``, shape (height, cell), values 0..255."""
        g = self._glyphs.get(c)
        if g is None:
            from PIL import Image, ImageDraw

            img = Image.new("L", (self.cell, self.height), 0)
            ImageDraw.Draw(img).text((0, 0), c, font=self.pil, fill=255)
            g = np.asarray(img, dtype=np.uint16)
            self._glyphs[c] = g
        return g

    def width(self, text: str) -> int:
        """Width of ``text`` [px]."""
        return self.cell * len(text)

    def draw(self, frame: NDArray[np.uint8], x: int, y: int, text: str, rgb: tuple[int, int, int]) -> None:
        """Blends ``text`` into ``frame`` with its top-left corner at (x, y), clipped to the frame."""
        if not text:
            return
        mask = np.concatenate([self.glyph(c) for c in text], axis=1)
        h = min(mask.shape[0], frame.shape[0] - y)
        w = min(mask.shape[1], frame.shape[1] - x)
        if h <= 0 or w <= 0:
            return
        a = mask[:h, :w, None]
        region = frame[y : y + h, x : x + w]
        col = np.asarray(rgb, dtype=np.uint16)
        region[:] = ((region.astype(np.uint16) * (255 - a) + col * a + 127) // 255).astype(np.uint8)


def _darken(frame: NDArray[np.uint8], x0: int, y0: int, w: int, h: int) -> None:
    region = frame[y0 : y0 + h, x0 : x0 + w]
    region[:] = (region.astype(np.uint16) * 105 >> 8).astype(np.uint8)  # to ~40 %


class Overlay:
    """Text and contact border for frames of one size."""

    def __init__(self, width: int, height: int) -> None:
        self.font = self._fitting_font(width, max(10, round(height / 34)))
        self.label_font = GlyphFont(max(11, round(height / 26)))
        self.big_size = max(14, round(height / 12))
        self._big: Any = None
        self.border = max(3, round(height / 80))

    @staticmethod
    def _fitting_font(width: int, size: int) -> GlyphFont:
        """The HUD font: ``size``, or smaller (down to MIN_FONT_SIZE) until HUD_CHARS fit in ``width``.

        The size follows the frame's height; on a narrow frame (a side-by-side panel, a portrait
        video) the widest fixed-format lines would be cut off at the right edge.
        """
        font = GlyphFont(size)
        while size > MIN_FONT_SIZE and font.width("M" * HUD_CHARS) + 2 * (size // 2) > width:
            size -= 1
            font = GlyphFont(size)
        return font

    @staticmethod
    def lines(p: Panel, f: int) -> tuple[list[str], bool]:
        """The HUD's lines for frame ``f`` and whether the frame shows a contact."""
        clear = p.clearance[f]
        touched = [f"O{i + 1}" for i in np.nonzero(p.contact[f])[0]]
        if p.floor is not None and p.floor[f]:  # check counts the floor as a violation: so does the HUD
            touched.append("floor")
        contact = bool(touched)
        if clear.size:
            i = int(np.argmin(clear))
            least = f"least clearance {clear[i]:6.3f} m (O{i + 1})"
        else:
            least = "no obstacles"
        status = CONTACT_PREFIX + (", ".join(touched) if touched else "none")
        head = f"t = {p.time[f]:6.2f} s"
        if p.j_star is not None:
            head += f"    j* = {int(p.j_star[f]):3d}"
        if p.phi is not None:
            head += f"    phi = {p.phi[f]:6.3f}"
        lines = [head]
        if p.theta is not None:
            lines.append("theta_j* = [" + " ".join(f"{v:4.2f}" for v in p.theta[f]) + "]")
        if p.active is None:  # a controller that logs no ACBF rows: nothing to say of them
            lines += [least, status]
        else:
            active = [f"O{i + 1}" for i in np.nonzero(p.active[f])[0]]
            lines += [least, f"{status}    ACBF active: {', '.join(active) if active else '-'}"]
        if p.tilt is not None and p.saturated is not None:  # quadrotor plant
            sat = ", ".join(f"{d + 1}" for d in np.nonzero(p.saturated[f])[0]) or "-"
            lines.append(f"tilt {p.tilt[f, 0]:4.1f} / {p.tilt[f, 1]:4.1f} deg    rotors saturated: {sat}")
        return lines, contact

    def draw(self, frame: NDArray[np.uint8], p: Panel, f: int, label: str | None) -> NDArray[np.uint8]:
        """Draws the overlay onto ``frame`` (modified in place and returned)."""
        lines, contact = self.lines(p, f)
        font = self.font
        pad = font.size // 2
        line_h = int(font.size * 1.25)
        box_w = min(frame.shape[1], max(font.width(s) for s in lines) + 2 * pad)
        box_h = min(frame.shape[0], line_h * len(lines) + 2 * pad)
        _darken(frame, 0, 0, box_w, box_h)
        for n, s in enumerate(lines):
            alert = contact and s.startswith(CONTACT_PREFIX)  # the status line, wherever it falls
            font.draw(frame, pad, pad + n * line_h, s, ALERT_RGB if alert else TEXT_RGB)
        if label:
            lf = self.label_font
            w = min(lf.width(label) + 2 * pad, frame.shape[1])
            h = int(lf.size * 1.5)
            x0 = max(0, (frame.shape[1] - w) // 2)
            y0 = max(0, frame.shape[0] - h - pad)
            _darken(frame, x0, y0, w, h)
            lf.draw(frame, x0 + pad, y0 + h // 8, label, LABEL_RGB)
        if contact:
            self._contact(frame)
        return frame

    def _contact(self, frame: NDArray[np.uint8]) -> None:
        """Red border and a big stroked "CONTACT" (PIL: contact frames only)."""
        from PIL import Image, ImageDraw

        b = self.border
        red = np.array([255, 0, 0], dtype=np.uint8)
        frame[:b], frame[-b:], frame[:, :b], frame[:, -b:] = red, red, red, red
        if self._big is None:
            self._big = _pil_font(self.big_size)
        img = Image.fromarray(frame)
        draw = ImageDraw.Draw(img)
        text = "CONTACT"
        w = int(draw.textlength(text, font=self._big))
        draw.text(
            ((img.width - w) // 2, int(0.78 * img.height) - self.big_size),
            text,
            font=self._big,
            fill=(255, 30, 30),
            stroke_width=2,
            stroke_fill=(0, 0, 0),
        )
        frame[:] = np.asarray(img)
