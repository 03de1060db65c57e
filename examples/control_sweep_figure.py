"""The README's sampled-data figure from a control sweep's summary:

    udetask campaign configs/twolink-control-sweep.yaml --out results/sweep
    python examples/control_sweep_figure.py results/sweep results/control-sweep.png

It shows how slow and late a digital controller may be: MAX error (t > 2 s, the larger axis)
and the number of logged samples outside the box against the control period, one line per
controller and delay; and it prints, per controller and delay, the largest period at which
the box was kept (every run ``ok`` with 0 samples outside), or "none".

The output file is required and never replaced unless ``--force`` is given (the README's
``docs/control-sweep.png`` is tracked: regenerate it with ``--force`` on purpose).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pandas as pd

STYLES = {0.0: "-", 0.001: "--", 0.002: ":"}
COLORS = {"ude": "tab:red", "adaptive_nn": "tab:blue", "idcsmc": "tab:green"}


def largest_kept_period(group: pd.DataFrame) -> float | None:
    """The largest control period (s) whose runs all ended ``ok`` with no sample outside the
    box, or None when no period did."""
    kept = [period for period, runs in group.groupby("control.period")
            if ((runs["status"] == "ok") & (runs["constraint_violations"] == 0)).all()]
    return max(kept) if kept else None


def draw(df: pd.DataFrame, out: Path) -> list[str]:
    """Write the figure to ``out``; return the lines that say the largest kept periods."""
    df = df.assign(max_error=df[[c for c in df.columns if c.startswith("max_error_")]]
                   .max(axis=1))
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    lines = []
    for (ctrl, delay), g in df.groupby(["controller", "control.delay"]):
        g = g.groupby("control.period", as_index=False).agg(
            max_error=("max_error", "max"), violations=("constraint_violations", "max"))
        kw = {"color": COLORS.get(ctrl), "linestyle": STYLES.get(delay, "-"), "marker": "o",
              "markersize": 3, "label": f"{ctrl}, delay {1000 * delay:g} ms"}
        ax1.plot(1000 * g["control.period"], g["max_error"], **kw)
        ax2.plot(1000 * g["control.period"], g["violations"], **kw)
        largest = largest_kept_period(df[(df["controller"] == ctrl)
                                         & (df["control.delay"] == delay)])
        kept = "none (no period kept it)" if largest is None else f"{1000 * largest:g} ms"
        lines.append(f"{ctrl:12s} delay {1000 * delay:3g} ms: largest period that keeps the "
                     f"box {kept}")
    ax1.set(xlabel="control period (ms)", ylabel="MAX error, t > 2 s (m)", yscale="log")
    ax2.set(xlabel="control period (ms)", ylabel="samples outside the box")
    ax2.legend(fontsize=7, ncol=1)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="the campaign's --out folder")
    parser.add_argument("out", type=Path, help="the PNG to write (e.g. results/sweep.png)")
    parser.add_argument("--force", action="store_true", help="replace an existing OUT")
    args = parser.parse_args(argv)
    summary = args.folder / "summary.parquet"
    if not summary.is_file():
        print(f"error: {str(summary)!r} does not exist; give the --out folder of a finished "
              "`udetask campaign configs/twolink-control-sweep.yaml`", file=sys.stderr)
        return 2
    if args.out.exists() and not args.force:
        print(f"error: {str(args.out)!r} already exists; pass --force to replace it or name "
              "another file", file=sys.stderr)
        return 2
    if not args.out.parent.is_dir():
        print(f"error: {str(args.out.parent)!r} is not a folder; create it or name another "
              "file", file=sys.stderr)
        return 2
    if args.out.suffix.lower() != ".png":
        print(f"error: {str(args.out)!r} is not a .png file name; name one, e.g. sweep.png",
              file=sys.stderr)
        return 2
    df = pd.read_parquet(summary)
    missing = {"controller", "control.period", "control.delay", "status",
               "constraint_violations"} - set(df.columns)
    if missing:
        print(f"error: {str(summary)!r} is not a control sweep's summary (no column "
              f"{', '.join(sorted(missing))})", file=sys.stderr)
        return 2
    for line in draw(df, args.out):
        print(line)
    print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
