"""Figures of results (matplotlib, Agg backend: files, no window)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from torquemin.result import Result  # noqa: E402

#: One colour per method, the same in every figure.
METHOD_COLORS = {
    "mtn": "tab:blue", "mtnb": "tab:orange", "ptr": "tab:green", "mbp": "tab:red",
    "mtnd": "tab:purple", "mbpd": "tab:brown",
}
#: The report's names.
METHOD_LABELS = {"mtn": "MTN", "mtnb": "MTNB", "ptr": "PTR", "mbp": "MBP",
                 "mtnd": "MTND", "mbpd": "MBPD"}


def method_color(name: str) -> str:
    return METHOD_COLORS.get(name, "tab:gray")


def method_label(name: str) -> str:
    return METHOD_LABELS.get(name, name.upper())


def save_figure(fig, path: str | os.PathLike, dpi: int = 130) -> Path:
    """Save atomically (temporary name, then rename) and close the figure."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    finally:
        plt.close(fig)
    return path


def torque_profiles(results: Sequence[Result], title: str = "", clip: float | None = 3.0):
    """Torque per joint over time [N m vs s], one panel per joint, limits dashed.

    Where a curve leaves ``clip`` times the limit, the y range stays at that and the
    method's legend entry says "(clipped)", so the limits stay readable.
    """
    n = results[0].tau.shape[1]
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.4), sharex=True, squeeze=False)
    axes = axes[0]
    clipped = set()
    for j, ax in enumerate(axes):
        lo, hi = results[0].torque_lower[j], results[0].torque_upper[j]
        for r in results:
            ax.plot(r.t, r.tau[:, j], color=method_color(r.method), lw=1.3,
                    label=method_label(r.method))
            if clip and (r.tau[:, j].max() > clip * hi or r.tau[:, j].min() < clip * lo):
                clipped.add(r.method)
        ax.axhline(hi, color="k", ls="--", lw=0.9)
        ax.axhline(lo, color="k", ls="--", lw=0.9)
        if clip:
            span = max(abs(lo), abs(hi))
            data = np.concatenate([r.tau[:, j] for r in results])
            top = min(max(data.max(), hi), clip * span)
            bottom = max(min(data.min(), lo), -clip * span)
            pad = 0.08 * (top - bottom)
            ax.set_ylim(bottom - pad, top + pad)
        ax.set_title(f"joint {j + 1}  (limit ±{hi:g} N m)")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("torque [N m]")
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    labels = [f"{lab} (clipped)" if any(method_label(m) == lab for m in clipped) else lab
              for lab in labels]
    fig.legend(handles, labels, loc="upper center", ncol=len(labels),
               bbox_to_anchor=(0.5, 1.02), frameon=False)
    if title:
        fig.suptitle(title, y=1.09)
    fig.tight_layout()
    return fig


def save_torque_profile(result: Result, path: str | os.PathLike) -> Path:
    """One run's torque profile with its limits, as a PNG."""
    title = f"{result.meta.get('scenario', '')}: {method_label(result.method)}"
    return save_figure(torque_profiles([result], title=title), path)
