"""Figures of results (matplotlib, Agg backend: files, no window)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from torquemin._files import atomic_output  # noqa: E402
from torquemin.core.result import Result  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

#: One colour per method, the same in every figure.
METHOD_COLORS = {
    "mtn": "tab:blue", "mtnb": "tab:orange", "ptr": "tab:green", "mbp": "tab:red",
    "mtnd": "tab:purple", "mbpd": "tab:brown",
    "mbpb": "tab:cyan", "mbpbd": "tab:olive", "mbpbr": "tab:pink", "mpc": "tab:gray",
    "optimal": "black",
}
#: The report's names, and ours for the methods beyond it.
METHOD_LABELS = {"mtn": "MTN", "mtnb": "MTNB", "ptr": "PTR", "mbp": "MBP",
                 "mtnd": "MTND", "mbpd": "MBPD", "mbpb": "MBPB", "mbpbd": "MBPBD",
                 "mbpbr": "MBPBR", "mpc": "MPC", "optimal": "optimum"}


#: Line style per method: the damped variants dashed, so they stay apart from the
#: undamped methods they are drawn over.
METHOD_LINESTYLES = {"mtnd": "--", "mbpd": "--", "mbpbd": "--"}
#: Line width per method: MTN wide (as in the report), so that MBP, which nearly
#: coincides with it on the short motion, stays visible on top of it.
METHOD_LINEWIDTHS = {"mtn": 3.4}


def method_color(name: str) -> str:
    return METHOD_COLORS.get(name, "tab:gray")


def method_linestyle(name: str) -> str:
    return METHOD_LINESTYLES.get(name, "-")


def method_style(name: str) -> dict:
    """Matplotlib line keywords of a method: colour, style, width and label."""
    return {"color": method_color(name), "ls": method_linestyle(name),
            "lw": METHOD_LINEWIDTHS.get(name, 1.4),
            "alpha": 0.55 if name in METHOD_LINEWIDTHS else 1.0,
            "label": method_label(name)}


def method_label(name: str) -> str:
    return METHOD_LABELS.get(name, name.upper())


def result_label(result: Result) -> str:
    """A run's name in legends: the method's, and for a whole-motion optimum its
    variant (``optimum (bounded, at rest)``)."""
    if result.method != "optimal":
        return method_label(result.method)
    params = result.meta.get("params", {})
    parts = [p for p, on in (("bounded", params.get("bounds")), ("at rest", params.get("rest")))
             if on]
    return method_label("optimal") + (f" ({', '.join(parts)})" if parts else "")


def result_style(result: Result) -> dict:
    """:func:`method_style` of a run; the optimum at rest drawn solid, the others
    dash-dotted, so the two optima stay apart."""
    style = method_style(result.method)
    if result.method == "optimal":
        style.update(lw=1.8, ls="-" if result.meta.get("params", {}).get("rest") else "-.")
    style["label"] = result_label(result)
    return style


def save_figure(fig: Figure, path: str | os.PathLike, dpi: int = 130) -> Path:
    """Save atomically (temporary name, then rename) and close the figure."""
    try:
        with atomic_output(path) as tmp:
            fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
    finally:
        plt.close(fig)
    return Path(path)


def _clipped_range(series: Sequence[np.ndarray], lower: float, upper: float,
                   clip: float | None) -> tuple[float, float]:
    """y range that shows every curve, the limits, and at most ``clip`` times the limit."""
    data = np.concatenate([np.ravel(s) for s in series])
    top, bottom = max(data.max(), upper), min(data.min(), lower)
    if clip:
        span = max(abs(lower), abs(upper))
        top, bottom = min(top, clip * span), max(bottom, -clip * span)
    pad = 0.08 * (top - bottom)
    return bottom - pad, top + pad


def _mark_clipped(ax, t: np.ndarray, y: np.ndarray, bottom: float, top: float,
                  color: str, unit: str) -> bool:
    """Mark where ``y`` leaves ``[bottom, top]``: a triangle at the edge over each
    excursion's extreme, and the value of the largest one. Returns whether it does."""
    outside = (y > top) | (y < bottom)
    if not outside.any():
        return False
    edges = np.flatnonzero(np.diff(np.concatenate([[0], outside.astype(np.int8), [0]])))
    for first, stop in zip(edges[::2], edges[1::2]):
        k = first + int(np.argmax(np.abs(y[first:stop])))
        above = y[k] > top
        ax.plot(t[k], top if above else bottom, marker="^" if above else "v", color=color,
                ms=7, ls="none", clip_on=False, zorder=5)
    k = int(np.argmax(np.abs(np.where(outside, y, 0.0))))
    above = y[k] > top
    ax.annotate(f"peak {y[k]:.3g} {unit}", (t[k], top if above else bottom),
                xytext=(4, -12 if above else 5), textcoords="offset points", fontsize=8,
                color=color, ha="left", zorder=6)
    return True


def _outlier_top(series: Sequence[np.ndarray], clip: float | None) -> float:
    """Top of a y range from 0: the largest value, or ``clip`` times the second largest
    curve's peak when one curve towers over the others (plus a margin)."""
    peaks = np.sort([np.max(y) for y in series])
    top = peaks[-1]
    if clip and len(peaks) > 1 and peaks[-1] > clip * peaks[-2]:
        top = clip * peaks[-2]
    return 1.08 * top


def _figure_legend(fig, handles, labels, title: str = "") -> None:
    """One legend above the panels, with the figure's title on top of it (so the two
    never overlap)."""
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 6),
               bbox_to_anchor=(0.5, 1.0), frameon=False, title=title or None,
               title_fontsize="large")


def _torque_panels(axes, results: Sequence[Result], styles: Sequence[dict],
                   clip: float | None) -> set[str]:
    """Torque of each joint over time [N m vs s], one axis per joint, limits dashed and
    written; returns the labels of the curves clipped at ``clip`` times the limit."""
    clipped = set()
    for j, ax in enumerate(axes):
        lo, hi = results[0].torque_lower[j], results[0].torque_upper[j]
        for r, style in zip(results, styles):
            ax.plot(r.t, r.tau[:, j], **style)
        ax.axhline(hi, color="k", ls="--", lw=0.9, label="limit")
        ax.axhline(lo, color="k", ls="--", lw=0.9)
        bottom, top = _clipped_range([r.tau[:, j] for r in results], lo, hi, clip)
        ax.set_ylim(bottom, top)
        for r, style in zip(results, styles):
            if _mark_clipped(ax, r.t, r.tau[:, j], bottom, top, style["color"], "N m"):
                clipped.add(style["label"])
        ax.set_ylabel(f"joint {j + 1} [N m]")
        ax.text(1.0, 1.0, f"limit ±{hi:g} N m", transform=ax.transAxes, ha="right",
                va="bottom", fontsize=8, color="0.3")
        ax.grid(alpha=0.3)
    return clipped


def _norm_panels(axes, results: Sequence[Result], styles: Sequence[dict],
                 clip: float | None) -> set[str]:
    """``||tau||`` [N m] on ``axes[0]`` and ``||qd||`` [rad/s] on ``axes[1]`` over time;
    returns the labels of the curves clipped above ``clip`` times the others' peak."""
    panels = ((axes[0], "||tau|| [N m]", "N m", lambda r: np.linalg.norm(r.tau, axis=1)),
              (axes[1], "||qd|| [rad/s]", "rad/s", lambda r: np.linalg.norm(r.qd, axis=1)))
    clipped = set()
    for ax, ylabel, unit, value in panels:
        series = [value(r) for r in results]
        for r, y, style in zip(results, series, styles):
            ax.plot(r.t, y, **style)
        top = _outlier_top(series, clip)
        ax.set_ylim(0, top)
        for r, y, style in zip(results, series, styles):
            if _mark_clipped(ax, r.t, y, -np.inf, top, style["color"], unit):
                clipped.add(style["label"])
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    return clipped


def _finish(fig, axes, clipped: set[str], title: str) -> None:
    """x label on the last axis, one legend (clipped curves marked) with the title."""
    axes[-1].set_xlabel("time [s]")
    handles, labels = axes[0].get_legend_handles_labels()
    labels = [f"{lab} (clipped)" if lab in clipped else lab for lab in labels]
    fig.tight_layout(h_pad=0.6)
    _figure_legend(fig, handles, labels, title)


def torque_profiles(results: Sequence[Result], title: str = "",
                    clip: float | None = 3.0) -> Figure:
    """Torque per joint over time [N m vs s], one panel per joint, limits dashed.

    Where a curve leaves ``clip`` times the limit, the y range stays at that, a triangle
    marks each excursion, the panel names the peak value, and the method's legend entry
    says "(clipped)", so the limits stay readable.
    """
    n = results[0].tau.shape[1]
    fig, axes = plt.subplots(n, 1, figsize=(8.0, 1.9 * n + 0.9), sharex=True, squeeze=False)
    axes = axes[:, 0]
    clipped = _torque_panels(axes, results, [result_style(r) for r in results], clip)
    _finish(fig, axes, clipped, title)
    return fig


def arm_motions(results: Sequence[Result], robot: Any, instants: int = 9,
                title: str = "") -> Figure:
    """The arm drawn at ``instants`` evenly spaced times, one panel per run [m].

    The start configuration is black, the end one thick in the method's colour, those
    between thin; the end-effector path is dotted and the desired line dashed grey.
    ``robot`` needs ``joint_positions(q)`` (the planar arm has it).
    """
    cols = 2 if len(results) > 1 else 1
    rows = int(np.ceil(len(results) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 4.0 * rows + 0.5), sharex=True,
                             sharey=True, squeeze=False)
    frames = {}
    for r in results:
        idx = np.unique(np.linspace(0, r.steps - 1, instants).round().astype(int))
        frames[r.method] = (idx, [robot.joint_positions(r.q[k]) for k in idx])
    points = np.vstack([p for _, ps in frames.values() for p in ps] + [r.x for r in results])
    span_lo, span_hi = points.min(axis=0), points.max(axis=0)
    margin = 0.08 * (span_hi - span_lo).max()
    for ax, r in zip(axes.flat, results):
        color = method_color(r.method)
        idx, arms = frames[r.method]
        ax.plot(r.x_desired[:, 0], r.x_desired[:, 1], color="0.6", ls="--", lw=2.2,
                label="desired line")
        for arm in arms[1:-1]:
            ax.plot(arm[:, 0], arm[:, 1], color=color, lw=0.9, alpha=0.55, marker="o", ms=2.5,
                    label="in between")
        ax.plot(arms[0][:, 0], arms[0][:, 1], color="k", lw=2.6, marker="o", ms=4,
                label="start")
        ax.plot(arms[-1][:, 0], arms[-1][:, 1], color=color, lw=3.0, marker="o", ms=4,
                label="end")
        ax.plot(r.x[:, 0], r.x[:, 1], color="k", ls=":", lw=1.4, label="end-effector path")
        ax.plot(0, 0, marker="s", color="k", ms=7, ls="none")
        step = (idx[1] - idx[0]) * r.dt if idx.size > 1 else 0.0
        ax.set_title(f"{method_label(r.method)}  (arm every {step:.2g} s)", color=color)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlim(span_lo[0] - margin, span_hi[0] + margin)
        ax.set_ylim(span_lo[1] - margin, span_hi[1] + margin)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("x [m]")
    for ax in axes[:, 0]:
        ax.set_ylabel("y [m]")
    for ax in axes.flat[len(results):]:
        ax.set_visible(False)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    unique = dict(zip(labels, handles))
    fig.tight_layout()
    _figure_legend(fig, list(unique.values()), list(unique), title)
    return fig


def norms(results: Sequence[Result], clip: float | None = 2.0, title: str = "") -> Figure:
    """``||tau||`` [N m] and ``||qd||`` [rad/s] over time [s], one curve per run.

    A curve above ``clip`` times the largest peak of the other runs is clipped and marked
    (MTNB on ``long``), so the others stay readable.
    """
    fig, axes = plt.subplots(2, 1, figsize=(8.0, 5.6), sharex=True)
    clipped = _norm_panels(axes, results, [result_style(r) for r in results], clip)
    _finish(fig, axes, clipped, title)
    return fig


def beyond(background: Sequence[Result], foreground: Sequence[Result], title: str = "",
           clip: float | None = 1.5, norm_clip: float | None = 2.0) -> Figure:
    """Torque per joint [N m], ``||tau||`` [N m] and ``||qd||`` [rad/s] over time [s]:
    the ``foreground`` runs (bounded preview methods, the optima) drawn bold over the
    ``background`` runs (the report's methods) drawn thin and faint, one panel per
    joint then the two norms. Clipping as in :func:`torque_profiles` and :func:`norms`
    (``clip`` times the limit, ``norm_clip`` times the other runs' peak norm)."""
    results = list(background) + list(foreground)
    styles = [dict(result_style(r), lw=1.0, alpha=0.35) for r in background]
    styles += [dict(result_style(r), lw=max(result_style(r)["lw"], 1.8), alpha=1.0)
               for r in foreground]
    n = results[0].tau.shape[1]
    fig, axes = plt.subplots(n + 2, 1, figsize=(8.0, 1.9 * (n + 2) + 0.9), sharex=True,
                             squeeze=False)
    axes = axes[:, 0]
    clipped = _torque_panels(axes[:n], results, styles, clip)
    clipped |= _norm_panels(axes[n:], results, styles, norm_clip)
    _finish(fig, axes, clipped, title)
    return fig


def future_torque(entries: Sequence[tuple[str, str, str, Result]], clip: float | None = 3.0,
                  title: str = "") -> Figure:
    """Norm of each method's estimated future torque [N m] over the time it is made [s].

    ``entries``: ``(label, colour, line style, result)``; each result needs
    ``tau_future`` (PTR: one step ahead; MBP: ``preview_steps`` ahead).
    """
    fig, ax = plt.subplots(figsize=(8.0, 3.8))
    series = [np.linalg.norm(r.tau_future, axis=1) for *_, r in entries]
    for (label, color, ls, r), y in zip(entries, series):
        ax.plot(r.t, y, color=color, ls=ls, lw=1.5, label=label)
    top = _outlier_top(series, clip)
    ax.set_ylim(0, top)
    for (_, color, _, r), y in zip(entries, series):
        _mark_clipped(ax, r.t, y, -np.inf, top, color, "N m")
    ax.set_xlabel("time t_k the estimate is made [s]")
    ax.set_ylabel("||estimated tau(t_k + T)|| [N m]")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    handles, labels = ax.get_legend_handles_labels()
    _figure_legend(fig, handles, labels, title)
    return fig


def preview_sweep(rows: Sequence[dict], torque_limits: Sequence[float],
                  title: str = "") -> Figure:
    """MBP against its preview length ``T`` [s]: peak ``|tau_j|`` per joint [N m] with the
    limit, and the final ``||qd||`` [rad/s].

    ``rows``: one dict per preview with ``preview_time`` [s], ``peak_abs_torque`` (per
    joint, N m) and ``final_joint_speed_norm`` [rad/s].
    """
    rows = sorted(rows, key=lambda row: row["preview_time"])
    T = np.array([row["preview_time"] for row in rows])
    peaks = np.array([row["peak_abs_torque"] for row in rows])
    n = peaks.shape[1]
    color = method_color("mbp")
    fig, axes = plt.subplots(1, n + 1, figsize=(3.1 * (n + 1), 3.2), sharex=True)
    for j in range(n):
        ax = axes[j]
        ax.plot(T, peaks[:, j], color=color, marker="o", lw=1.4, label="MBP peak |tau|")
        ax.axhline(torque_limits[j], color="k", ls="--", lw=0.9, label="limit")
        ax.set_ylim(0, max(peaks[:, j].max(), torque_limits[j]) * 1.15)
        ax.set_title(f"joint {j + 1}: peak |tau| [N m]", fontsize=10)
        ax.set_xlabel("preview T [s]")
        ax.grid(alpha=0.3)
    ax = axes[n]
    speed = [row["final_joint_speed_norm"] for row in rows]
    ax.plot(T, speed, color=color, marker="s", lw=1.4, label="MBP final ||qd||")
    ax.set_ylim(0, max(speed) * 1.15)
    ax.set_title("final ||qd|| [rad/s]", fontsize=10)
    ax.set_xlabel("preview T [s]")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    handles, labels = axes[0].get_legend_handles_labels()
    h2, l2 = axes[n].get_legend_handles_labels()
    _figure_legend(fig, handles + h2, labels + l2, title)
    return fig


def save_torque_profile(result: Result, path: str | os.PathLike) -> Path:
    """One run's torque profile with its limits, as a PNG."""
    title = f"{result.meta.get('scenario', '')}: {method_label(result.method)}"
    return save_figure(torque_profiles([result], title=title), path)
