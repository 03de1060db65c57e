"""Figures of a comparison (the paper's Figs. 1-4) with matplotlib, written as PNG."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from udetask.results import SimResult

COLORS = {"ude": "tab:red", "adaptive_nn": "tab:blue", "idcsmc": "tab:green"}
LABELS = {"ude": "Proposed (UDE)", "adaptive_nn": "Adaptive NN", "idcsmc": "IDCSMC"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _style(name: str, k: int) -> dict:
    return {"color": COLORS.get(name, f"C{k + 3}"), "label": LABELS.get(name, name), "lw": 1.1}


def comparison_figures(results: dict[str, SimResult], folder: Path) -> dict[str, str]:
    """Write Figs. 1-4 into ``folder``; returns {title: file name}."""
    plt = _plt()
    first = next(iter(results.values()))
    axes_names = first.axis_names
    m = len(axes_names)
    n = first.series["tau_cmd"].shape[1]
    files: dict[str, str] = {}

    # Fig. 1: outputs, desired output and both bounds
    fig, axs = plt.subplots(m, 1, figsize=(9, 2.6 * m), sharex=True, squeeze=False)
    for i in range(m):
        ax = axs[i, 0]
        ax.plot(first.time, first.series["yd"][:, i], "k--", lw=1.0, label="desired $y_d$")
        ax.plot(first.time, first.series["bound_lower"][:, i], color="0.5", lw=0.9,
                label="bounds $-F_{i1}, F_{i2}$")
        ax.plot(first.time, first.series["bound_upper"][:, i], color="0.5", lw=0.9)
        for k, (name, res) in enumerate(results.items()):
            ax.plot(res.time, res.series["y"][:, i], **_style(name, k))
        ax.set_ylabel(f"$y_{i + 1}$ ({axes_names[i]}) [m]")
        ax.grid(alpha=0.3)
    axs[0, 0].legend(loc="upper right", fontsize=8, ncol=3)
    axs[-1, 0].set_xlabel("t [s]")
    fig.suptitle("Fig. 1  Tracking performance")
    files["Fig. 1: tracking performance"] = _save(fig, folder / "fig1_outputs.png")

    # Fig. 2: tracking errors (full run and a zoom after the transient)
    fig, axs = plt.subplots(m, 2, figsize=(11, 2.6 * m), squeeze=False)
    for i in range(m):
        for k, (name, res) in enumerate(results.items()):
            e = res.series["y"][:, i] - res.series["yd"][:, i]
            axs[i, 0].plot(res.time, e, **_style(name, k))
            late = res.time > 2.0
            axs[i, 1].plot(res.time[late], e[late], **_style(name, k))
        axs[i, 0].set_ylabel(f"$e_{{3{i + 1}}}$ [m]")
        axs[i, 1].set_title(f"$e_{{3{i + 1}}}$, t > 2 s", fontsize=9)
        for ax in axs[i]:
            ax.grid(alpha=0.3)
    axs[0, 0].legend(fontsize=8)
    for ax in axs[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle("Fig. 2  Tracking error")
    files["Fig. 2: tracking error"] = _save(fig, folder / "fig2_errors.png")

    # Fig. 3: control inputs, commanded (thin) and applied (thick), with the limits
    fig, axs = plt.subplots(n, 1, figsize=(9, 2.2 * n), sharex=True, squeeze=False)
    for j in range(n):
        ax = axs[j, 0]
        for k, (name, res) in enumerate(results.items()):
            st = _style(name, k)
            ax.plot(res.time, res.series["tau_applied"][:, j], **st)
            ax.plot(res.time, res.series["tau_cmd"][:, j], color=st["color"], lw=0.6,
                    ls=":", alpha=0.8)
        lim = first.torque_limit[j]
        ax.axhline(lim, color="k", lw=0.8, ls="--")
        ax.axhline(-lim, color="k", lw=0.8, ls="--")
        ax.set_ylim(-2.5 * lim, 2.5 * lim)
        ax.set_ylabel(f"$\\tau_{j + 1}$ [N m]")
        ax.grid(alpha=0.3)
    axs[0, 0].legend(fontsize=8, ncol=3, title="applied (solid), commanded (dotted), "
                     "±$U_m$ (dashed)", title_fontsize=8)
    axs[-1, 0].set_xlabel("t [s]")
    fig.suptitle("Fig. 3  Control input")
    files["Fig. 3: control input"] = _save(fig, folder / "fig3_inputs.png")

    # Fig. 4: the UDE's estimate against the true lumped disturbance D_x
    with_ude = {k: r for k, r in results.items() if "D_hat" in r.series}
    if with_ude:
        fig, axs = plt.subplots(m, 1, figsize=(9, 2.6 * m), sharex=True, squeeze=False)
        for i in range(m):
            ax = axs[i, 0]
            for k, (name, res) in enumerate(with_ude.items()):
                ax.plot(res.time, res.series["Dx"][:, i], color="k", lw=1.0,
                        label="true $D_x$" if k == 0 else None)
                ax.plot(res.time, res.series["D_hat"][:, i], color=COLORS.get(name, "C3"),
                        lw=1.0, ls="--", label=f"UDE estimate $\\hat D_x$ ({name})")
            vals = np.concatenate([r.series["Dx"][r.time > 0.5, i] for r in with_ude.values()])
            if vals.size:
                pad = 0.2 * (vals.max() - vals.min() + 1e-9)
                ax.set_ylim(vals.min() - pad, vals.max() + pad)
            ax.set_ylabel(f"$D_{{x{i + 1}}}$ [N]")
            ax.grid(alpha=0.3)
        axs[0, 0].legend(fontsize=8)
        axs[-1, 0].set_xlabel("t [s]")
        fig.suptitle("Fig. 4  Model uncertainties and external disturbance estimation")
        files["Fig. 4: disturbance estimation"] = _save(fig, folder / "fig4_disturbance.png")
    return files


def _save(fig, path: Path) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path.name
