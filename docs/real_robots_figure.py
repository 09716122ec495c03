"""Regenerate the "Real robots" page's table and docs/img/panda_line_torque.png.

    python docs/real_robots_figure.py            # every method on panda_line (PTR ~30 s)
    python docs/make_figures.py --robots         # the same, with the other figures

Prints the metrics as a Markdown table and writes the torque profiles of every method,
one panel per joint, the limits dashed.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import torquemin as tm  # noqa: E402
from torquemin.viz.plotting import (METHOD_COLORS, method_color, method_label,  # noqa: E402
                                    save_figure)
from torquemin.scenarios.run import run_scenario  # noqa: E402

#: The y range of a panel ends at this multiple of the joint's limit.
CLIP = 3.0
#: Colours for methods that plotting.METHOD_COLORS does not know.
SPARE_COLORS = ("k", "gold", "navy", "lime")


def colors(names):
    """One distinct colour per method name: its own (``METHOD_COLORS``; mpc's is grey,
    which the last version took for "unknown" and gave mbpbd's olive), else a spare."""
    spare = iter(SPARE_COLORS)
    return {n: method_color(n) if n in METHOD_COLORS else next(spare, "k") for n in names}


def torque_grid(results, title: str, columns: int = 4):
    """Torque per joint over time [N m vs s] on a grid of panels, limits dashed."""
    n = results[0].tau.shape[1]
    rows = -(-n // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(3.6 * columns, 2.8 * rows), sharex=True,
                             squeeze=False)
    for j, ax in enumerate(axes.flat):
        if j >= n:
            ax.axis("off")
            continue
        hi = results[0].torque_upper[j]
        palette = colors([r.method for r in results])
        for r in results:
            ax.plot(r.t, r.tau[:, j], color=palette[r.method], lw=1.1,
                    label=method_label(r.method))
        for level in (hi, -hi):
            ax.axhline(level, color="k", ls="--", lw=0.8)
        ax.set_ylim(-CLIP * hi, CLIP * hi)
        ax.set_title(f"joint {j + 1} (limit ±{hi:g} N m)", fontsize=9)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("torque [N m]")
        ax.grid(alpha=0.3)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=len(labels), frameon=False,
               bbox_to_anchor=(0.5, 1.03))
    fig.suptitle(title, y=1.07)
    fig.tight_layout()
    return fig


def markdown(rows) -> str:
    lines = ["| method | peak abs torque per joint [N m] | steps over a limit | "
             "max ‖τ‖ [N m] | final ‖q̇‖ [rad/s] | max tracking error [m] | step [us] |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for m in rows:
        over = max(m["over_limit_fraction"])
        lines.append(f"| {method_label(m['method'])} | "
                     f"{', '.join(f'{v:.3g}' for v in m['peak_abs_torque'])} | "
                     f"{over:.0%} | {m['max_torque_norm']:.4g} | "
                     f"{m['final_joint_speed_norm']:.3g} | {m['max_tracking_error']:.2e} | "
                     f"{m['step_time_us_median']:.0f} |")
    return "\n".join(lines)


def main(scenario: str = "panda_line", out: Path | None = None) -> Path:
    """Run every method on ``scenario``, print the table, write the figure into ``out``
    (default docs/img/) and return its path."""
    loaded = tm.load_scenario(scenario)
    results = [run_scenario(loaded, name) for name in tm.METHODS]
    print(markdown([tm.metrics(r) for r in results]))
    folder = Path(out) if out is not None else Path(__file__).resolve().parent / "img"
    path = save_figure(torque_grid(results, f"{scenario}: {loaded.description}"),
                       folder / f"{scenario}_torque.png", dpi=110)
    print(f"wrote {path}")
    return path


if __name__ == "__main__":
    main(*sys.argv[1:])
