"""Draw docs/img/robot_studies.png: every run of the Panda and xArm7 studies as a point,
its tracking error against its final joint speed, one panel per study and plant.

    python docs/robot_studies_figure.py "Panda, model plant=DIR" "Panda, MuJoCo=DIR" ... \\
        --optima DIR [DIR ...] [--method mpc] [--out docs/img/robot_studies.png]

(``python docs/make_figures.py --robot-studies TITLE=DIR ... --robot-optima DIR ...``
calls it the same way.)

Each ``TITLE=DIR`` is a results folder of ``torquemin sweep`` (for example
``studies/panda_reach.toml`` with ``--plant mujoco``); a title with "MuJoCo" in it takes
the goal's 2 mm, any other 1 mm. ``--optima`` are folders whose ``optimal`` rows label
motions: a run whose motion the optimum calls infeasible or unknown is drawn as a
cross, one it solves as a ring, one it was not asked about as a dot. The goal's box
(tracked and at rest, 0.05 rad/s) is shaded; runs past a limit would be red (none in
the 2026-12-24 sweeps).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from torquemin.sweeps.sweep import load_table  # noqa: E402
from torquemin.viz.plotting import save_figure  # noqa: E402

#: The goal's rest threshold [rad/s] (final ||qd|| after the hold).
REST = 0.05
#: Values below these are drawn at them (log axes) [mm, rad/s].
FLOOR_MM, FLOOR_SPEED = 0.1, 1e-6


def panel(text: str) -> tuple[str, Path]:
    """``(title, folder)`` of a ``TITLE=DIR`` argument; ``ValueError`` without ``=``."""
    title, sep, folder = text.partition("=")
    if not sep:
        raise ValueError(f"{text!r} is not TITLE=DIR")
    return title, Path(folder)


def labels(folders: list[Path]) -> dict[str, str]:
    """motion_id -> the optimum's feasibility label, from the ``optimal`` rows."""
    out: dict[str, str] = {}
    for folder in folders:
        for row in load_table(folder).to_pylist():
            if row["method"] == "optimal":
                out[row["motion_id"]] = row["feasibility"]
    return out


def draw(panels: list[tuple[str, Path]], feasibility: dict[str, str], method: str,
         out: Path) -> Path:
    cols = min(2, len(panels))
    rows_ = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows_, cols, figsize=(5.6 * cols, 4.2 * rows_), sharey=True,
                             squeeze=False)
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    for ax, (title, folder) in zip(axes.flat, panels):
        rows = [r for r in load_table(folder).to_pylist() if r["method"] == method]
        track_mm = 2.0 if "mujoco" in title.lower() else 1.0
        raw_err = np.array([r["max_tracking_error"] * 1e3 for r in rows])
        raw_speed = np.array([r["final_joint_speed_norm"] for r in rows])
        err, speed = np.maximum(raw_err, FLOOR_MM), np.maximum(raw_speed, FLOOR_SPEED)
        over = np.array([r["steps_over_any_limit"] > 0 for r in rows])
        label = np.array([feasibility.get(r["motion_id"], "not asked") for r in rows])
        ax.fill_between([FLOOR_MM * 0.5, track_mm], FLOOR_SPEED * 0.3, REST, color="#d8f0d8",
                        zorder=0, label="goal met")
        ax.axvline(track_mm, color="0.5", lw=0.8, ls="--")
        ax.axhline(REST, color="0.5", lw=0.8, ls="--")
        for name, marker, kw in (("not asked", ".", dict(color="tab:blue", s=12)),
                                 ("feasible", "o", dict(facecolors="none",
                                                        edgecolors="tab:green", s=40)),
                                 ("infeasible", "x", dict(color="tab:orange", s=40)),
                                 ("unknown", "+", dict(color="tab:purple", s=50))):
            pick = (label == name) & ~over
            if pick.any():
                ax.scatter(err[pick], speed[pick], marker=marker, zorder=3,
                           label=f"optimum: {name} ({pick.sum()})", **kw)
        if over.any():
            ax.scatter(err[over], speed[over], color="red", marker="s", zorder=4,
                       label=f"over a limit ({over.sum()})")
        ok = (raw_err < track_mm) & (raw_speed < REST) & ~over
        met = int(ok.sum())
        if met:
            ax.annotate(f"{met} runs: {raw_err[ok].min():.2f}-{raw_err[ok].max():.2f} mm,\n"
                        f"final speed up to {raw_speed[ok].max():.1e} rad/s",
                        xy=(np.median(err[ok]), np.median(speed[ok])), xytext=(2.5, 3e-5),
                        fontsize=8, arrowprops=dict(arrowstyle="->", color="0.3"))
        ax.set_title(f"{title}: goal met on {met} of {len(rows)}", fontsize=10)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(FLOOR_MM * 0.5, 300)
        ax.set_ylim(FLOOR_SPEED * 0.3, 5)
        ax.set_xlabel(f"max tracking error [mm] (goal < {track_mm:g} mm)")
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    for ax in axes[:, 0]:
        ax.set_ylabel(f"final ||qd|| after the hold [rad/s] (goal < {REST:g})")
    fig.suptitle(f"{method} on the robot studies, one point per motion "
                 f"(values below {FLOOR_MM:g} mm and {FLOOR_SPEED:g} rad/s drawn at them)",
                 fontsize=10)
    fig.tight_layout()
    return save_figure(fig, out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("panels", nargs="+", help="TITLE=DIR, one panel each")
    parser.add_argument("--optima", nargs="*", default=[], type=Path,
                        help="folders whose optimal rows label the motions")
    parser.add_argument("--method", default="mpc")
    parser.add_argument("--out", type=Path,
                        default=Path(__file__).resolve().parent / "img" / "robot_studies.png")
    args = parser.parse_args()
    try:
        panels = [panel(text) for text in args.panels]
    except ValueError as exc:
        parser.error(str(exc))
    print(f"wrote {draw(panels, labels(args.optima), args.method, args.out)}")


if __name__ == "__main__":
    main()
