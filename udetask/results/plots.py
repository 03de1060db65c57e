"""Figures of one run or of a comparison (the paper's Figs. 1-4), with matplotlib.

Each controller is drawn with the label and colour its result carries (declared on the
controller class).  The MAX window of Fig. 2 is the run's ``max_error_after``; Fig. 3's range
follows the torques, with the saturation limits ±U_m drawn where they fall in that range.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any, Protocol

import numpy as np


class PlottedRun(Protocol):
    """What a figure reads of a run (a :class:`~udetask.results.result.SimResult` has it):
    figures take any object with these attributes, so this module needs no run type and
    ``SimResult.plot`` can import it without a circle."""

    time: np.ndarray
    series: dict[str, np.ndarray]
    axis_names: list[str]
    torque_limit: np.ndarray
    controller: str
    controller_color: str

    @property
    def label(self) -> str: ...

    @property
    def max_error_after(self) -> float: ...

FILES = {"Fig. 1: tracking performance": "fig1_outputs.png",
         "Fig. 2: tracking error": "fig2_errors.png",
         "Fig. 3: control input": "fig3_inputs.png",
         "Fig. 4: disturbance estimation": "fig4_disturbance.png"}


#: the resolution of the written figures (dots per inch)
DPI = 110
#: the margins of every figure, inches (left, right, bottom, top), and the space between
#: axes (fractions of an axis): fixed, so no layout engine runs
MARGINS_IN = (0.95, 0.15, 0.5, 0.5)
SPACING = {"hspace": 0.35, "wspace": 0.22}


def _plt():
    """pyplot; without a display (and no backend chosen) the file-only Agg backend."""
    import os

    import matplotlib

    if "MPLBACKEND" not in os.environ and not os.environ.get("DISPLAY") \
            and "inline" not in matplotlib.get_backend():
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


class _Canvas:
    """New figures: pyplot's (interactive use: ``plt.show()`` shows them) or, for files,
    matplotlib's object API on the Agg canvas (no pyplot, no global figure manager), with
    at most ``points`` points per line (the pixels a line spans can show no more)."""

    def __init__(self, for_files: bool) -> None:
        self.for_files = for_files
        if not for_files:
            self._plt = _plt()

    def subplots(self, rows: int, cols: int, figsize: tuple[float, float],
                 sharex: bool = False) -> tuple[Any, Any]:
        if not self.for_files:
            return self._plt.subplots(rows, cols, figsize=figsize, sharex=sharex,
                                      squeeze=False)
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=figsize, dpi=DPI)
        FigureCanvasAgg(fig)
        width, height = figsize
        left, right, bottom, top = MARGINS_IN
        fig.subplots_adjust(left=left / width, right=1 - right / width, bottom=bottom / height,
                            top=1 - top / height, **SPACING)
        return fig, fig.subplots(rows, cols, sharex=sharex, squeeze=False)

    def points(self, fig: Any, cols: int) -> int | None:
        """The most points worth drawing on one line of ``fig`` (two per pixel column of an
        axis: its minimum and maximum), or None for interactive figures (zoomable)."""
        if not self.for_files:
            return None
        left, right, _, _ = MARGINS_IN
        width = (fig.get_figwidth() - left - right) * DPI / cols
        return max(2, int(2 * width))


def decimated(t: np.ndarray, y: np.ndarray, points: int | None) -> tuple[np.ndarray, ...]:
    """At most about ``points`` points of the line (t, y): each of ``points / 2`` runs of
    consecutive samples keeps its minimum and maximum, in their order, so the drawn envelope
    is the full line's (a chattering torque still fills its band); a non-finite sample is
    kept where one occurs (the line breaks there), and the first and last samples always."""
    size = t.shape[0]
    if points is None or size <= points:
        return t, y
    width = -(-size // max(1, points // 2))          # samples per run
    runs = size // width
    keep = [np.array([0, size - 1])]
    finite = np.isfinite(y)
    if finite.all():
        block = y[: runs * width].reshape(runs, width)
        starts = np.arange(runs) * width
        keep += [starts + block.argmin(axis=1), starts + block.argmax(axis=1)]
        tail = range(runs * width, size)
    else:
        tail = range(0, size)
    for a in range(tail.start, tail.stop, width):      # what the blocks did not cover
        ok = finite[a: a + width]
        if not ok.all():
            keep.append(np.array([a + int(np.argmin(ok))]))
        if ok.any():
            chunk = np.where(ok, y[a: a + width], np.nan)
            keep.append(np.array([a + int(np.nanargmin(chunk)), a + int(np.nanargmax(chunk))]))
    index = np.unique(np.concatenate(keep))
    return t[index], y[index]


def _style(res: PlottedRun, k: int) -> dict[str, Any]:
    return {"color": res.controller_color or f"C{k}", "label": res.label, "lw": 1.1}


def _case(results: dict[str, PlottedRun]) -> tuple[PlottedRun, list[str], int, int, float]:
    first = next(iter(results.values()))
    return (first, first.axis_names, len(first.axis_names), first.series["tau_cmd"].shape[1],
            first.max_error_after)


def _tracking(canvas: _Canvas, results: dict[str, PlottedRun]) -> Any:
    """Fig. 1: outputs, desired output and both bounds."""
    case = _case(results)
    first = case[0]
    axes_names = case[1]
    m = case[2]
    fig, axs = canvas.subplots(m, 1, (9, 2.6 * m), sharex=True)
    pts = canvas.points(fig, 1)
    for i in range(m):
        ax = axs[i, 0]
        ax.plot(*decimated(first.time, first.series["yd"][:, i], pts), "k--", lw=1.0,
                label="desired $y_d$")
        ax.plot(*decimated(first.time, first.series["bound_lower"][:, i], pts), color="0.5",
                lw=0.9, label="bounds $-F_{i1}, F_{i2}$")
        ax.plot(*decimated(first.time, first.series["bound_upper"][:, i], pts), color="0.5",
                lw=0.9)
        for k, res in enumerate(results.values()):
            ax.plot(*decimated(res.time, res.series["y"][:, i], pts), **_style(res, k))
        ax.set_ylabel(f"$y_{i + 1}$ ({axes_names[i]}) [m]")
        ax.grid(alpha=0.3)
    axs[0, 0].legend(loc="upper right", fontsize=8, ncol=3)
    axs[-1, 0].set_xlabel("t [s]")
    fig.suptitle("Fig. 1  Tracking performance")
    return fig


def _errors(canvas: _Canvas, results: dict[str, PlottedRun]) -> Any:
    """Fig. 2: tracking errors (the whole run and a zoom after the transient)."""
    case = _case(results)
    m = case[2]
    after = case[4]
    fig, axs = canvas.subplots(m, 2, (11, 2.6 * m))
    pts = canvas.points(fig, 2)
    for i in range(m):
        for k, res in enumerate(results.values()):
            e = res.series["y"][:, i] - res.series["yd"][:, i]
            axs[i, 0].plot(*decimated(res.time, e, pts), **_style(res, k))
            late = res.time > after
            axs[i, 1].plot(*decimated(res.time[late], e[late], pts), **_style(res, k))
        axs[i, 0].set_ylabel(f"$e_{{3{i + 1}}}$ [m]")
        axs[i, 1].set_title(f"$e_{{3{i + 1}}}$, t > {after:g} s", fontsize=9)
        for ax in axs[i]:
            ax.grid(alpha=0.3)
    axs[0, 0].legend(fontsize=8)
    for ax in axs[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle("Fig. 2  Tracking error")
    return fig


def _inputs(canvas: _Canvas, results: dict[str, PlottedRun]) -> Any:
    """Fig. 3: control inputs, commanded (thin) and applied (thick), with the limits."""
    case = _case(results)
    first = case[0]
    n = case[3]
    fig, axs = canvas.subplots(n, 1, (9, 2.2 * n), sharex=True)
    pts = canvas.points(fig, 1)
    for j in range(n):
        ax = axs[j, 0]
        peak = 0.0
        for k, res in enumerate(results.values()):
            st = _style(res, k)
            ax.plot(*decimated(res.time, res.series["tau_applied"][:, j], pts), **st)
            ax.plot(*decimated(res.time, res.series["tau_cmd"][:, j], pts),
                    color=st["color"], lw=0.6, ls=":", alpha=0.8)
            applied = np.abs(res.series["tau_applied"][:, j])
            if applied.size and np.isfinite(applied).any():
                peak = max(peak, float(np.nanmax(applied)))
        lim = float(first.torque_limit[j])
        span = 1.3 * peak if peak > 0 else lim
        if lim <= 1.6 * max(peak, 1e-12):   # the limits are drawn when they are in range
            ax.axhline(lim, color="k", lw=0.8, ls="--")
            ax.axhline(-lim, color="k", lw=0.8, ls="--")
            span = max(span, 1.25 * lim)
        ax.set_ylim(-span, span)
        ax.set_ylabel(f"$\\tau_{j + 1}$ [N m]")
        ax.grid(alpha=0.3)
    axs[0, 0].legend(fontsize=8, ncol=3, title="applied (solid), commanded (dotted), "
                     "±$U_m$ (dashed)", title_fontsize=8)
    axs[-1, 0].set_xlabel("t [s]")
    fig.suptitle("Fig. 3  Control input")
    return fig


def _disturbance(canvas: _Canvas, results: dict[str, PlottedRun]) -> Any:
    """Fig. 4: the UDE's estimate against the true lumped disturbance D_x (None without a
    UDE run)."""
    case = _case(results)
    m = case[2]
    with_ude = {k: r for k, r in results.items() if "D_hat" in r.series}
    if with_ude:
        fig, axs = canvas.subplots(m, 1, (9, 2.6 * m), sharex=True)
        pts = canvas.points(fig, 1)
        for i in range(m):
            ax = axs[i, 0]
            for k, res in enumerate(with_ude.values()):
                ax.plot(*decimated(res.time, res.series["Dx"][:, i], pts), color="k", lw=1.0,
                        label="true $D_x$" if k == 0 else None)
                ax.plot(*decimated(res.time, res.series["D_hat"][:, i], pts),
                        color=res.controller_color or "C3",
                        lw=1.0, ls="--", label=f"UDE estimate $\\hat D_x$ ({res.controller})")
            vals = np.concatenate([r.series["Dx"][r.time > 0.5, i] for r in with_ude.values()])
            vals = vals[np.isfinite(vals)]
            if vals.size:
                pad = 0.2 * (vals.max() - vals.min() + 1e-9)
                ax.set_ylim(vals.min() - pad, vals.max() + pad)
            ax.set_ylabel(f"$D_{{x{i + 1}}}$ [N]")
            ax.grid(alpha=0.3)
        axs[0, 0].legend(fontsize=8)
        axs[-1, 0].set_xlabel("t [s]")
        fig.suptitle("Fig. 4  Model uncertainties and external disturbance estimation")
        return fig
    return None


#: each figure's title and the function that draws it
FIGURES = (("Fig. 1: tracking performance", _tracking), ("Fig. 2: tracking error", _errors),
           ("Fig. 3: control input", _inputs), ("Fig. 4: disturbance estimation", _disturbance))


def run_figures(results: dict[str, PlottedRun], folder: str | Path | None = None
                ) -> dict[str, Any]:
    """Figs. 1-4 for the runs in ``results`` (one or several controllers on one case).

    With ``folder`` each figure is written there (file names in :data:`FILES`), drawn with
    matplotlib's object API and at most the points the pixels can show (:func:`decimated`);
    without, they are pyplot's, every sample drawn.  Returns {title: matplotlib figure}.
    """
    canvas = _Canvas(for_files=folder is not None)
    figs: dict[str, Any] = {}
    for title, draw in FIGURES:
        fig = draw(canvas, results)
        if fig is None:
            continue
        figs[title] = fig
        if folder is not None:
            fig.savefig(Path(folder) / FILES[title], dpi=DPI)
        else:
            fig.tight_layout()
    return figs


def preload() -> None:
    """Import matplotlib's object API and draw one small figure (fonts, mathtext): what the
    first figure would otherwise pay.  ``udetask compare``'s figure process calls it while the
    parent validates and runs (:mod:`udetask.figure_process`)."""
    fig, axs = _Canvas(for_files=True).subplots(1, 1, (2.0, 1.5))
    axs[0, 0].plot([0.0, 1.0], [0.0, 1.0], label="$y_1$ [m]")
    axs[0, 0].legend()
    fig.canvas.draw()


def draw(results: dict[str, PlottedRun], folder: Path, titles: Iterable[str]) -> None:
    """Write the figures of ``titles`` (of :data:`FIGURES`) for ``results`` into ``folder``,
    drawn with matplotlib's object API and at most the points the pixels can show.
    ``udetask compare`` has them drawn by :mod:`udetask.figure_process`."""
    titles = set(titles)
    canvas = _Canvas(for_files=True)
    for title, figure in FIGURES:
        if title in titles:
            fig = figure(canvas, results)
            if fig is not None:
                fig.savefig(folder / FILES[title], dpi=DPI)
