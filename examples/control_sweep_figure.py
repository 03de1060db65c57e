"""The README's sampled-data figure from a control sweep's summary:

    udetask campaign configs/twolink-control-sweep.yaml --out results/sweep
    python examples/control_sweep_figure.py results/sweep [docs/control-sweep.png]

MAX error (t > 2 s, the larger axis) and the number of logged samples outside the box against
the control period, one line per controller and delay; and, per controller and delay, the
largest period at which the box was kept in every run.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pandas as pd


def main(folder: str, out: str = "docs/control-sweep.png") -> None:
    df = pd.read_parquet(Path(folder) / "summary.parquet")
    df["max_error"] = df[[c for c in df.columns if c.startswith("max_error_")]].max(axis=1)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    styles = {0.0: "-", 0.001: "--", 0.002: ":"}
    colors = {"ude": "tab:red", "adaptive_nn": "tab:blue", "idcsmc": "tab:green"}
    for (ctrl, delay), g in df.groupby(["controller", "control.delay"]):
        g = g.sort_values("control.period")
        kw = {"color": colors.get(ctrl), "linestyle": styles.get(delay, "-"), "marker": "o",
              "markersize": 3, "label": f"{ctrl}, delay {1000 * delay:g} ms"}
        ax1.plot(1000 * g["control.period"], g["max_error"], **kw)
        ax2.plot(1000 * g["control.period"], g["constraint_violations"], **kw)
        kept = g[(g["constraint_violations"] == 0) & g["status"].isin(["ok"])]
        largest = 1000 * kept["control.period"].max() if len(kept) else float("nan")
        print(f"{ctrl:12s} delay {1000 * delay:3g} ms: largest period that keeps the box "
              f"{largest:g} ms")
    ax1.set(xlabel="control period (ms)", ylabel="MAX error, t > 2 s (m)", yscale="log")
    ax2.set(xlabel="control period (ms)", ylabel="samples outside the box")
    ax2.legend(fontsize=7, ncol=1)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print(f"written {out}")


if __name__ == "__main__":
    main(*sys.argv[1:])
