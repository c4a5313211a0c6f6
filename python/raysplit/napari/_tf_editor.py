"""A transfer-function editor for the napari dock: the TF's control points over the layer's
histogram, as the viewer page's editor has them. Drag a point (its value across, its
absorption up), double-click empty space to add one (its colour interpolated), double-click a
point to pick its colour, right-click a point to remove it (two stay at least).
"""

from __future__ import annotations

import math

import numpy as np
from qtpy.QtCore import QPointF, QRectF, Qt, Signal
from qtpy.QtGui import QBrush, QColor, QPainter, QPen, QPolygonF
from qtpy.QtWidgets import QColorDialog, QWidget

#: Margin around the plot (px): points at the ends of the range stay grabbable.
MARGIN = 8
#: How near (px) a press must be to a point to take it.
GRAB = 8
#: The absorption axis reaches this many times the largest absorption the editor was given.
HEADROOM = 1.5
#: Values the histogram counts at most.
HIST_SAMPLES = 1 << 22


def to_srgb(x: float) -> float:
    """The sRGB encoding of a linear channel (TF colours are linear; the screen's are not)."""
    x = min(max(x, 0.0), 1.0)
    return 12.92 * x if x <= 0.0031308 else 1.055 * x ** (1 / 2.4) - 0.055


def to_linear(x: float) -> float:
    """The linear value of an sRGB-encoded channel."""
    return x / 12.92 if x <= 0.04045 else ((x + 0.055) / 1.055) ** 2.4


def _qcolor(c) -> QColor:
    return QColor.fromRgbF(*(to_srgb(x) for x in c))


class TfEditor(QWidget):
    """The TF's points over a histogram; ``changed`` is emitted after every edit. :meth:`tf`
    gives the TF, :meth:`set_tf` replaces it (with the value range and the histogram shown)."""

    changed = Signal()

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setMinimumHeight(120)
        self.setToolTip(
            "drag a point: value across, absorption up; double-click: add a point (on a point: its colour); "
            "right-click a point: remove it"
        )
        self._d: list[float] = [0.0, 1.0]
        self._a: list[float] = [0.0, 1.0]
        self._c: list[tuple[float, float, float]] = [(1.0, 1.0, 1.0)] * 2
        self._lo, self._hi = 0.0, 1.0
        self._a_max = 1.0
        self._hist = None  # counts, log-scaled to [0, 1]
        self._drag = None

    # -- The TF ------------------------------------------------------------------------------

    def set_tf(self, tf, value_range, values=None):
        """Shows ``tf`` (a :class:`raysplit.TransferFunction`) over ``value_range`` (lo, hi),
        with the histogram of ``values`` (an array; NaN left out) when given."""
        lo, hi = (float(x) for x in value_range)
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ValueError(f"invalid value_range: {value_range!r}: must be finite")
        if hi <= lo:
            hi = lo + 1.0
        self._lo, self._hi = lo, hi
        self._d, self._a = [float(x) for x in tf.density], [float(x) for x in tf.absorption]
        self._c = [tuple(float(x) for x in c) for c in tf.color]
        self._a_max = max(max(self._a) * HEADROOM, 1e-12)
        if values is not None:
            v = np.asarray(values).ravel()
            if v.size > HIST_SAMPLES:
                v = v[:: v.size // HIST_SAMPLES]  # a regular sample: the shape, at once
            v = v.astype(np.float64)
            counts, _ = np.histogram(v[np.isfinite(v)], bins=256, range=(lo, hi))
            log = np.log1p(counts.astype(np.float64))
            self._hist = log / log.max() if log.max() > 0 else log
        self.update()

    def tf(self):
        """The edited TF (:class:`raysplit.TransferFunction`)."""
        from .._raysplit import TransferFunction

        return TransferFunction(density=list(self._d), absorption=list(self._a), color=[list(c) for c in self._c])

    # -- Pixels and values -------------------------------------------------------------------

    def plot_rect(self) -> QRectF:
        """Where the range (across) and the absorption axis (up, 0 at the bottom) are drawn."""
        return QRectF(MARGIN, MARGIN, max(1, self.width() - 2 * MARGIN), max(1, self.height() - 2 * MARGIN))

    def point_pos(self, i: int) -> QPointF:
        """Where point ``i`` is drawn."""
        r = self.plot_rect()
        x = r.left() + (self._d[i] - self._lo) / (self._hi - self._lo) * r.width()
        y = r.bottom() - min(self._a[i] / self._a_max, 1.0) * r.height()
        return QPointF(x, y)

    def _value_at(self, x: float, y: float) -> tuple[float, float]:
        r = self.plot_rect()
        fx = min(max((x - r.left()) / r.width(), 0.0), 1.0)
        fy = min(max((r.bottom() - y) / r.height(), 0.0), 1.0)
        return self._lo + fx * (self._hi - self._lo), fy * self._a_max

    def _nearest(self, p: QPointF):
        best, best_d = None, GRAB
        for i in range(len(self._d)):
            q = self.point_pos(i)
            dist = math.hypot(q.x() - p.x(), q.y() - p.y())
            if dist <= best_d:
                best, best_d = i, dist
        return best

    # -- Drawing -----------------------------------------------------------------------------

    def paintEvent(self, _event):
        p = QPainter(self)
        p.setRenderHint(QPainter.RenderHint.Antialiasing)
        r = self.plot_rect()
        p.fillRect(self.rect(), QColor(38, 41, 48))
        if self._hist is not None and len(self._hist):
            p.setPen(Qt.PenStyle.NoPen)
            p.setBrush(QBrush(QColor(110, 115, 125)))
            n = len(self._hist)
            w = r.width() / n
            for k, h in enumerate(self._hist):
                if h > 0:
                    p.drawRect(QRectF(r.left() + k * w, r.bottom() - h * r.height(), w, h * r.height()))
        pts = [self.point_pos(i) for i in range(len(self._d))]
        line = [QPointF(r.left(), pts[0].y()), *pts, QPointF(r.right(), pts[-1].y())]
        p.setPen(QPen(QColor(230, 230, 230), 1.5))
        p.setBrush(Qt.BrushStyle.NoBrush)
        p.drawPolyline(QPolygonF(line))
        for q, c in zip(pts, self._c):
            p.setPen(QPen(QColor(20, 20, 20), 1.0))
            p.setBrush(QBrush(_qcolor(c)))
            p.drawEllipse(q, 5.0, 5.0)
        p.end()

    # -- Editing -----------------------------------------------------------------------------

    def mousePressEvent(self, event):
        pos = event.position() if hasattr(event, "position") else QPointF(event.pos())
        i = self._nearest(pos)
        if i is None:
            return
        if event.button() == Qt.MouseButton.RightButton:
            self.remove_point(i)
        elif event.button() == Qt.MouseButton.LeftButton:
            self._drag = i

    def mouseMoveEvent(self, event):
        if self._drag is None:
            return
        pos = event.position() if hasattr(event, "position") else QPointF(event.pos())
        self.move_point(self._drag, *self._value_at(pos.x(), pos.y()))

    def mouseReleaseEvent(self, _event):
        self._drag = None

    def mouseDoubleClickEvent(self, event):
        pos = event.position() if hasattr(event, "position") else QPointF(event.pos())
        i = self._nearest(pos)
        if i is not None:
            c = QColorDialog.getColor(_qcolor(self._c[i]), self, "Colour of the point")
            if c.isValid():
                self.set_color(i, tuple(to_linear(x) for x in (c.redF(), c.greenF(), c.blueF())))
            return
        self.add_point(*self._value_at(pos.x(), pos.y()))

    def move_point(self, i: int, value: float, absorption: float):
        """Moves point ``i`` to ``value`` (kept between its neighbours: the points stay in
        order) and ``absorption`` (≥ 0)."""
        lo = self._d[i - 1] if i > 0 else -math.inf
        hi = self._d[i + 1] if i + 1 < len(self._d) else math.inf
        self._d[i] = min(max(float(value), lo), hi)
        self._a[i] = max(float(absorption), 0.0)
        self.update()
        self.changed.emit()

    def add_point(self, value: float, absorption: float) -> int:
        """Adds a point at ``value`` with ``absorption`` and the colour the TF has there;
        returns its index."""
        v = float(value)
        i = int(np.searchsorted(self._d, v, side="right"))
        color = tuple(float(np.interp(v, self._d, [c[ch] for c in self._c])) for ch in range(3))
        self._d.insert(i, v)
        self._a.insert(i, max(float(absorption), 0.0))
        self._c.insert(i, color)
        self.update()
        self.changed.emit()
        return i

    def remove_point(self, i: int):
        """Removes point ``i`` (not the last two)."""
        if len(self._d) <= 2:
            return
        for lst in (self._d, self._a, self._c):
            del lst[i]
        self.update()
        self.changed.emit()

    def set_color(self, i: int, color):
        """Point ``i``'s colour (linear RGB in [0, 1])."""
        self._c[i] = tuple(min(max(float(x), 0.0), 1.0) for x in color)
        self.update()
        self.changed.emit()
