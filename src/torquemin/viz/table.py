"""Plain-text tables of metrics for the terminal."""

from __future__ import annotations

from typing import Any, Sequence

from torquemin.core.metrics import UNITS


def _fmt(value: Any, digits: int = 3) -> str:
    if isinstance(value, list):
        return "[" + ", ".join(_fmt(v, digits) for v in value) + "]"
    if isinstance(value, float):
        return f"{value:.{digits + 1}g}"
    if isinstance(value, dict):
        return ", ".join(f"{k} {v}" for k, v in value.items()) or "-"
    return "-" if value is None else str(value)


def render(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """Left-aligned columns separated by two spaces, with a rule under the header."""
    cells = [[str(h) for h in headers]] + [[_fmt(v) for v in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


#: Columns of the one-line-per-run comparison table: (metric key, header with unit).
COMPARE_COLUMNS = (
    ("method", "method"),
    ("peak_abs_torque", "peak |tau| [N m]"),
    ("over_limit_fraction", "over limit"),
    ("max_torque_norm", "max ||tau|| [N m]"),
    ("torque_norm_sq_integral", "int ||tau||^2 [N^2 m^2 s]"),
    ("final_joint_speed_norm", "final ||qd|| [rad/s]"),
    ("max_tracking_error", "max err [m]"),
    ("step_time_us_median", "step [us]"),
    ("status_counts", "statuses"),
)


def metrics_table(metrics: dict[str, Any]) -> str:
    """One run's metrics, a row per metric."""
    rows = []
    for key, value in metrics.items():
        unit = UNITS.get(key, "")
        rows.append([key, value, unit])
    return render(["metric", "value", "unit"], rows)


def compare_table(rows: Sequence[dict[str, Any]]) -> str:
    """Several runs' metrics, a row per run."""
    return render([h for _, h in COMPARE_COLUMNS],
                  [[m.get(k) for k, _ in COMPARE_COLUMNS] for m in rows])
