"""What every figure of the project must satisfy, checked on the drawn figure (Agg): no axes
with nothing drawn (data, or a note saying why there is none), nothing drawn beyond the canvas,
no two titles on top of each other, units written ``(m)``, integer ticks on counts, every
reference line (``axhline``/``axvline``) named in a legend, and the panels with a time axis of
one figure on the same time range.

``audit(fig)`` returns the problems of one figure (empty if none); ``Audit`` records the
problems of every figure saved while it is active (``Figure.savefig`` is wrapped: the figure is
checked as it is written).
"""
from __future__ import annotations

import os
import re

import numpy as np

#: a unit in brackets at the end of an axis label ("distance [m]"): the project writes "(m)"
BRACKET_UNIT = re.compile(r"\[[^\]]*\]\s*$")
#: the label of a time axis in seconds ("t (s)", also "t [s]")
TIME_LABEL = re.compile(r"t\s*[(\[]s[)\]]")
TOL_PX = 1.0


def _inside(bb, W, H, tol=TOL_PX) -> bool:
    return bb.x0 >= -tol and bb.y0 >= -tol and bb.x1 <= W + tol and bb.y1 <= H + tol


def _crowded(a, b) -> bool:
    """Two text boxes that overlap, or come closer than a quarter of a line one above the other
    or half a line side by side (they read as one)."""
    h = min(a.height, b.height)
    return min(a.x1, b.x1) - max(a.x0, b.x0) > -0.5 * h and min(a.y1, b.y1) - max(a.y0, b.y0) > -0.25 * h


def _axis_labels(ax):
    out = [("x label", ax.xaxis.label), ("y label", ax.yaxis.label)]
    if hasattr(ax, "zaxis"):
        out.append(("z label", ax.zaxis.label))
    return out


def _titles(ax):
    return [t for t in (ax.title, ax._left_title, ax._right_title) if t.get_text().strip() and t.get_visible()]


def _is_reference_line(line) -> bool:
    x, y = np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)
    if x.size != 2 or y.size != 2:
        return False
    return (x[0] == x[1] and list(y) == [0.0, 1.0]) or (y[0] == y[1] and list(x) == [0.0, 1.0])


def _has_data(ax) -> bool:
    """Something drawn: data, or a note saying why there is none."""
    return bool(ax.lines or ax.collections or ax.images or ax.patches or ax.texts)


def audit(fig) -> list[str]:
    """The problems of one matplotlib figure, drawn at its own size and dpi."""
    fig.draw_without_rendering()  # the layout and the text extents, without rasterizing
    r = fig.canvas.get_renderer()
    W, H = fig.bbox.width, fig.bbox.height
    out = []
    tight = fig.get_tightbbox(r).transformed(fig.dpi_scale_trans)
    if not _inside(tight, W, H):
        out.append(f"drawn beyond the canvas: {tight.x0:.0f}..{tight.x1:.0f} x {tight.y0:.0f}..{tight.y1:.0f} px "
                   f"on {W:.0f} x {H:.0f}")
    sup = fig._suptitle if fig._suptitle is not None and fig._suptitle.get_text().strip() else None
    titles = [("suptitle", sup)] if sup is not None else []
    legends = [lg for lg in [a.get_legend() for a in fig.axes] + list(fig.legends) if lg is not None]
    legend_labels = {t.get_text() for lg in legends for t in lg.get_texts()}
    texts = list(titles) + [(f"figure text {t.get_text()!r}", t) for t in fig.texts]
    time_axes = []
    for i, ax in enumerate(fig.axes):
        if not ax.get_visible():
            continue
        name = f"axes {i} ({ax.get_title() or ax.get_ylabel() or '?'})"
        titles += [(f"title of {name}", t) for t in _titles(ax)]
        texts += [(f"title of {name}", t) for t in _titles(ax)]
        texts += [(f"text {t.get_text()!r} in {name}", t) for t in ax.texts]
        if ax.get_legend() is not None:
            texts.append((f"legend of {name}", ax.get_legend()))
        if not ax.axison:  # no axes drawn (a "no data" panel): no labels either
            continue
        texts += [(f"{w} of {name}", t) for w, t in _axis_labels(ax) if t.get_text().strip()]
        if not _has_data(ax):
            out.append(f"{name}: empty (nothing drawn)")
        for w, t in _axis_labels(ax):
            if BRACKET_UNIT.search(t.get_text()):
                out.append(f"{w} of {name}: unit in brackets: {t.get_text()!r} (write 'x (m)')")
        for axis, w in ((ax.xaxis, "x"), (ax.yaxis, "y")):
            if "(count)" in axis.label.get_text():
                lo, hi = sorted(axis.get_view_interval())
                locs = [v for v in axis.get_majorticklocs() if lo - 1e-9 <= v <= hi + 1e-9]
                frac = [v for v in locs if abs(v - round(v)) > 1e-9]
                if frac:
                    out.append(f"{w} axis of {name} counts but has fractional ticks {frac[:3]}")
        for ln in ax.lines:
            if _is_reference_line(ln) and (ln.get_label().startswith("_") or ln.get_label() not in legend_labels):
                out.append(f"{name}: a reference line ({ln.get_color()}) named in no legend")
        if TIME_LABEL.match(ax.get_xlabel()):
            time_axes.append((name, ax.get_xlim()))
    for what, t in texts:
        bb = t.get_window_extent(r)
        if bb.width > 0 and not _inside(bb, W, H):
            out.append(f"{what}: clipped ({bb.x0:.0f}..{bb.x1:.0f} x {bb.y0:.0f}..{bb.y1:.0f} px on {W:.0f} x {H:.0f})")
    boxes = [(w, t.get_window_extent(r)) for w, t in titles]
    for i, (wa, a) in enumerate(boxes):
        for wb, b in boxes[i + 1:]:
            if _crowded(a, b):
                out.append(f"{wa} and {wb} overlap or touch")
    if time_axes:
        lo = min(v[0] for _, v in time_axes)
        hi = max(v[1] for _, v in time_axes)
        for name, (a, b) in time_axes:
            if abs(a - lo) > 0.03 * (hi - lo) or abs(b - hi) > 0.03 * (hi - lo):
                out.append(f"{name}: time axis {a:.4g}..{b:.4g} s, other panels of the figure {lo:.4g}..{hi:.4g} s")
    return out


class Audit:
    """``with Audit() as a:`` checks every figure saved inside it (``Figure.savefig``, also through
    ``OwnedFolder.savefig``); ``a.problems`` maps a file name to its problems, ``a.names`` lists the
    names of every figure saved."""

    def __init__(self):
        self.problems: dict[str, list[str]] = {}
        self.names: list[str] = []
        self._name = None

    def __enter__(self):
        from matplotlib.figure import Figure

        from apogen.output import OwnedFolder

        self._orig = orig, orig_folder = Figure.savefig, OwnedFolder.savefig
        a = self

        def savefig(fig, fname, *args, **kw):
            name = a._name or (os.path.basename(os.fspath(fname)) if isinstance(fname, (str, os.PathLike))
                               else f"#{len(a.names)}")
            a.names.append(name)
            found = audit(fig)
            if found:
                a.problems[name] = found
            return orig(fig, fname, *args, **kw)

        def folder_savefig(folder, fig, name, **kw):
            a._name = name
            try:
                return orig_folder(folder, fig, name, **kw)
            finally:
                a._name = None

        Figure.savefig, OwnedFolder.savefig = savefig, folder_savefig
        return self

    def __exit__(self, *exc):
        from matplotlib.figure import Figure

        from apogen.output import OwnedFolder

        Figure.savefig, OwnedFolder.savefig = self._orig
        return False

    def report(self) -> str:
        return "\n".join(f"{n}:\n  " + "\n  ".join(p) for n, p in self.problems.items())
