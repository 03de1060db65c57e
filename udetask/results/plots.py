"""Figures of one run or of a comparison (the paper's Figs. 1-4), with matplotlib.

Each controller is drawn with the label and colour its result carries (declared on the
controller class).  The MAX window of Fig. 2 is the run's ``max_error_after``; Fig. 3's range
follows the torques, with the saturation limits ±U_m drawn where they fall in that range.
"""

from __future__ import annotations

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


def _plt():
    """pyplot; without a display (and no backend chosen) the file-only Agg backend."""
    import os

    import matplotlib

    if "MPLBACKEND" not in os.environ and not os.environ.get("DISPLAY") \
            and "inline" not in matplotlib.get_backend():
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _style(res: PlottedRun, k: int) -> dict[str, Any]:
    return {"color": res.controller_color or f"C{k}", "label": res.label, "lw": 1.1}


def run_figures(results: dict[str, PlottedRun], folder: str | Path | None = None
                ) -> dict[str, Any]:
    """Figs. 1-4 for the runs in ``results`` (one or several controllers on one case).

    With ``folder`` each figure is also written there (file names in :data:`FILES`).
    Returns {title: matplotlib figure}.
    """
    plt = _plt()
    first = next(iter(results.values()))
    axes_names = first.axis_names
    m = len(axes_names)
    n = first.series["tau_cmd"].shape[1]
    after = first.max_error_after
    figs: dict[str, Any] = {}

    # Fig. 1: outputs, desired output and both bounds
    fig, axs = plt.subplots(m, 1, figsize=(9, 2.6 * m), sharex=True, squeeze=False)
    for i in range(m):
        ax = axs[i, 0]
        ax.plot(first.time, first.series["yd"][:, i], "k--", lw=1.0, label="desired $y_d$")
        ax.plot(first.time, first.series["bound_lower"][:, i], color="0.5", lw=0.9,
                label="bounds $-F_{i1}, F_{i2}$")
        ax.plot(first.time, first.series["bound_upper"][:, i], color="0.5", lw=0.9)
        for k, res in enumerate(results.values()):
            ax.plot(res.time, res.series["y"][:, i], **_style(res, k))
        ax.set_ylabel(f"$y_{i + 1}$ ({axes_names[i]}) [m]")
        ax.grid(alpha=0.3)
    axs[0, 0].legend(loc="upper right", fontsize=8, ncol=3)
    axs[-1, 0].set_xlabel("t [s]")
    fig.suptitle("Fig. 1  Tracking performance")
    figs["Fig. 1: tracking performance"] = fig

    # Fig. 2: tracking errors (full run and a zoom after the transient)
    fig, axs = plt.subplots(m, 2, figsize=(11, 2.6 * m), squeeze=False)
    for i in range(m):
        for k, res in enumerate(results.values()):
            e = res.series["y"][:, i] - res.series["yd"][:, i]
            axs[i, 0].plot(res.time, e, **_style(res, k))
            late = res.time > after
            axs[i, 1].plot(res.time[late], e[late], **_style(res, k))
        axs[i, 0].set_ylabel(f"$e_{{3{i + 1}}}$ [m]")
        axs[i, 1].set_title(f"$e_{{3{i + 1}}}$, t > {after:g} s", fontsize=9)
        for ax in axs[i]:
            ax.grid(alpha=0.3)
    axs[0, 0].legend(fontsize=8)
    for ax in axs[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle("Fig. 2  Tracking error")
    figs["Fig. 2: tracking error"] = fig

    # Fig. 3: control inputs, commanded (thin) and applied (thick), with the limits
    fig, axs = plt.subplots(n, 1, figsize=(9, 2.2 * n), sharex=True, squeeze=False)
    for j in range(n):
        ax = axs[j, 0]
        peak = 0.0
        for k, res in enumerate(results.values()):
            st = _style(res, k)
            ax.plot(res.time, res.series["tau_applied"][:, j], **st)
            ax.plot(res.time, res.series["tau_cmd"][:, j], color=st["color"], lw=0.6,
                    ls=":", alpha=0.8)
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
    figs["Fig. 3: control input"] = fig

    # Fig. 4: the UDE's estimate against the true lumped disturbance D_x
    with_ude = {k: r for k, r in results.items() if "D_hat" in r.series}
    if with_ude:
        fig, axs = plt.subplots(m, 1, figsize=(9, 2.6 * m), sharex=True, squeeze=False)
        for i in range(m):
            ax = axs[i, 0]
            for k, res in enumerate(with_ude.values()):
                ax.plot(res.time, res.series["Dx"][:, i], color="k", lw=1.0,
                        label="true $D_x$" if k == 0 else None)
                ax.plot(res.time, res.series["D_hat"][:, i], color=res.controller_color or "C3",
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
        figs["Fig. 4: disturbance estimation"] = fig
    if folder is not None:
        for title, f in figs.items():
            f.tight_layout()
            f.savefig(Path(folder) / FILES[title], dpi=110)
    return figs


def comparison_figures(results: dict[str, PlottedRun], folder: Path) -> dict[str, str]:
    """Write Figs. 1-4 into ``folder``; returns {title: file name}."""
    plt = _plt()
    figs = run_figures(results, folder)
    for f in figs.values():
        plt.close(f)
    return {title: FILES[title] for title in figs}
