"""The report's findings as checks on saved results: does this run agree?

Every finding the report states about a figure of the ``short`` or ``long`` motion is a
:class:`Claim` whose verdict is computed here from the metrics of the runs (and a few
measures of their time series defined below), never typed in. The thresholds that turn
the report's words ("almost fully", "briefly", "whips") into numbers are named
constants, stated in each claim's evidence.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from torquemin.core.metrics import metrics
from torquemin.core.result import Result

#: "Almost fully used": peak |tau| at least this share of the limit.
ALMOST_FULL = 0.9
#: "(Nearly) inside the limits": peak |tau| / limit at most this.
NEARLY_INSIDE = 1.1
#: "Little torque" on joints 1 and 2: peak |tau| at most this share of the limit.
LITTLE = 0.5
#: "Extremely large": peak |tau| / limit at least this.
EXTREME = 3.0
#: "Robust": peak |tau| / limit at most this.
ROBUST = 1.25
#: "Briefly over": over the limit for at most this share of the steps (and not never).
BRIEF = 0.1
#: "Whip": the largest ||tau|| in the last ``WHIP_TAIL`` of the motion is at least
#: ``WHIP_RATIO`` times the largest before it.
WHIP_TAIL, WHIP_RATIO = 0.15, 1.5
#: "Perturbed at the start": within the first ``START_WINDOW`` seconds some joint's
#: torque has a second difference of at least ``ROUGH`` times its limit in one step
#: (a smooth profile at dt = 1 ms stays orders of magnitude below).
START_WINDOW, ROUGH = 0.2, 0.05
#: "The same with or without damping": largest difference at most this share of the
#: largest |tau| of the undamped method.
SAME = 0.15
#: "Comes to rest", relative to the motion (the report judges its figures by eye): final
#: ||qd|| at most this share of its peak. Issue 5's goal and the sweep summaries use the
#: absolute `stability.FINAL_SPEED` [rad/s] instead.
REST_FRACTION = 0.05
#: "Order of 1e-4 m": max tracking error below this [m].
TRACKING_ORDER = 1e-3
#: A jump in an estimated-torque curve: a one-step change of at least this share of
#: the curve's maximum.
JUMP = 0.05


@dataclass(frozen=True)
class Claim:
    """One finding of the report and whether this run agrees, with the numbers."""

    text: str
    agrees: bool
    evidence: str


# ------------------------------------------------------------------ measures
def in_motion(result: Result) -> np.ndarray:
    """Mask of the samples of the motion, ``0 <= t < duration`` (the sample at
    ``t = duration`` already has the reference at rest at the end point)."""
    duration = float(result.meta.get("duration", result.t[-1]))
    return result.t < duration - 1e-12


def whip_ratio(result: Result, tail: float = WHIP_TAIL) -> float:
    """Largest ``||tau||`` in the last ``tail`` of the motion over the largest before."""
    duration = float(result.meta.get("duration", result.t[-1]))
    norm = np.linalg.norm(result.tau, axis=1)
    inside = in_motion(result)
    late = inside & (result.t >= (1 - tail) * duration)
    early = inside & ~late
    return float(norm[late].max() / norm[early].max())


def start_roughness(result: Result, window: float = START_WINDOW) -> float:
    """Largest one-step second difference of a joint torque in the first ``window``
    seconds of the motion, over that joint's limit [-]."""
    stop = int(round(window / result.dt))
    tau = result.tau[:stop + 1]
    second = np.abs(np.diff(tau, n=2, axis=0))
    return float((second / result.torque_upper).max())


def future_norm(result: Result) -> np.ndarray:
    """``||estimated future torque||`` per sample [N m]."""
    return np.linalg.norm(result.tau_future, axis=1)


def segment_peaks(values: np.ndarray, jump: float = JUMP) -> list[tuple[int, float]]:
    """``(index, value)`` of the maximum of each piece of ``values`` between jumps (a
    one-step change of at least ``jump`` times the overall maximum)."""
    cuts = np.flatnonzero(np.abs(np.diff(values)) >= jump * values.max()) + 1
    bounds = [0, *cuts.tolist(), values.size]
    peaks = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b - a >= 2:
            k = a + int(np.argmax(values[a:b]))
            peaks.append((k, float(values[k])))
    return peaks


def _pct(x: float) -> str:
    return f"{100 * x:.0f}%"


# ------------------------------------------------------------------ the claims
Get = Callable[[str], Result]


def _peaks(get: Get, method: str) -> tuple[list[float], list[float]]:
    r = get(method)
    return metrics(r)["peak_abs_torque"], r.torque_upper.tolist()


def short_torque(get: Get) -> list[Claim]:
    claims = []
    used, inside, ev = True, True, []
    for m in ("ptr", "mtnb"):
        peak, lim = _peaks(get, m)
        ratio = [p / l for p, l in zip(peak, lim)]
        used &= ratio[2] >= ALMOST_FULL
        inside &= max(ratio) <= NEARLY_INSIDE
        ev.append(f"{m.upper()} joint 3 peak {peak[2]:.2f} N m ({_pct(ratio[2])} of the limit), "
                  f"largest peak/limit {max(ratio):.2f}")
    claims.append(Claim("PTR and MTNB use joint 3 almost fully and stay (nearly) inside the "
                        "limits.", bool(used and inside),
                        "; ".join(ev) + f" (thresholds: >= {_pct(ALMOST_FULL)} used, "
                        f"peak/limit <= {NEARLY_INSIDE})."))
    little, over, ev = True, True, []
    for m in ("mtn", "mbp"):
        peak, lim = _peaks(get, m)
        little &= peak[0] <= LITTLE * lim[0] and peak[1] <= LITTLE * lim[1]
        over &= peak[2] > lim[2]
        ev.append(f"{m.upper()} peaks {peak[0]:.1f}, {peak[1]:.1f}, {peak[2]:.2f} N m "
                  f"(limits {lim[0]:g}, {lim[1]:g}, {lim[2]:g})")
    claims.append(Claim("MTN and MBP use little torque on joints 1-2 but exceed joint 3's "
                        "limit.", bool(little and over),
                        "; ".join(ev) + f" (little: <= {_pct(LITTLE)} of the limit)."))
    return claims


def _mtnb_extreme(get: Get) -> Claim:
    value = metrics(get("mtnb"))["peak_normalised_torque"]
    peak = metrics(get("mtnb"))["peak_abs_torque"]
    return Claim("MTNB produces extremely large torques.", value >= EXTREME,
                 f"MTNB peaks {', '.join(f'{p:.0f}' for p in peak)} N m, {value:.1f} times "
                 f"a limit (threshold {EXTREME:g}).")


def _whip(get: Get, methods: tuple[str, ...], expect: bool, text: str) -> Claim:
    ratios = {m: whip_ratio(get(m)) for m in methods}
    agrees = all((r >= WHIP_RATIO) == expect for r in ratios.values())
    ev = ", ".join(f"{m.upper()} {r:.2f}" for m, r in ratios.items())
    return Claim(text, agrees, f"largest ||tau|| in the last {_pct(WHIP_TAIL)} of the motion "
                 f"over the largest before: {ev} (a whip: >= {WHIP_RATIO:g}).")


def _briefly_over_joint2(get: Get, methods: tuple[str, ...], text: str) -> Claim:
    shares = {m: metrics(get(m))["over_limit_fraction"][1] for m in methods}
    peaks = {m: metrics(get(m))["peak_abs_torque"][1] for m in methods}
    agrees = all(0 < s <= BRIEF for s in shares.values())
    ev = "; ".join(f"{m.upper()} joint 2 over its limit on {_pct(s)} of the steps, peak "
                   f"{peaks[m]:.1f} N m" for m, s in shares.items())
    return Claim(text, agrees, f"{ev} (briefly: more than 0, at most {_pct(BRIEF)}).")


def long_torque(get: Get) -> list[Claim]:
    robust = {m: metrics(get(m))["peak_normalised_torque"] for m in ("ptr", "mbp")}
    rough = start_roughness(get("ptr"))
    return [
        _mtnb_extreme(get),
        _whip(get, ("mtn",), True, "MTN whips near the end of the motion."),
        Claim("PTR and MBP are robust (torques stay near the limits).",
              all(v <= ROBUST for v in robust.values()),
              ", ".join(f"{m.upper()} peak/limit {v:.2f}" for m, v in robust.items())
              + f" (robust: <= {ROBUST:g})."),
        _briefly_over_joint2(get, ("mbp",), "MBP exceeds joint 2's limit briefly."),
        Claim("PTR's torque is perturbed at the start of the motion.", rough >= ROUGH,
              f"largest one-step second difference of a PTR torque in the first "
              f"{START_WINDOW:g} s: {rough:.2g} of the limit (perturbed: >= {ROUGH:g})."),
    ]


def short_damped(get: Get) -> list[Claim]:
    diffs = {}
    for plain, damped in (("mtn", "mtnd"), ("mbp", "mbpd")):
        a, b = get(plain).tau, get(damped).tau
        diffs[damped] = float(np.abs(a - b).max() / np.abs(a).max())
    return [Claim("With or without damping the torque profiles are (nearly) the same.",
                  all(v <= SAME for v in diffs.values()),
                  ", ".join(f"{m.upper()} differs from {m[:-1].upper()} by at most "
                            f"{_pct(v)} of its peak" for m, v in diffs.items())
                  + f" (the same: <= {_pct(SAME)}).")]


def long_damped(get: Get) -> list[Claim]:
    return [
        _whip(get, ("mtnd", "mbpd"), False,
              "With damping the end of the motion is smooth (no whip)."),
        _briefly_over_joint2(get, ("mtnd", "mbpd"),
                             "With damping joint 2 still exceeds its limit briefly."),
    ]


def short_norms(get: Get) -> list[Claim]:
    big = {m: metrics(get(m)) for m in ("ptr", "mtnb")}
    small = {m: metrics(get(m)) for m in ("mtn", "mbp")}
    key_t, key_v = "torque_norm_sq_integral", "max_joint_speed_norm"
    agrees = (min(v[key_t] for v in big.values()) > max(v[key_t] for v in small.values())
              and min(v[key_v] for v in big.values()) > max(v[key_v] for v in small.values()))
    ev = "; ".join(f"{m.upper()} int ||tau||^2 dt {v[key_t]:.0f} N^2 m^2 s, max ||qd|| "
                   f"{v[key_v]:.2f} rad/s" for m, v in {**big, **small}.items())
    return [Claim("PTR and MTNB use larger torques, and so larger joint speeds, than MTN "
                  "and MBP.", bool(agrees), ev + ".")]


def long_norms(get: Get) -> list[Claim]:
    energy = {m: metrics(get(m))["torque_norm_sq_integral"]
              for m in ("mtn", "mtnb", "ptr", "mbp")}
    best = min(energy, key=energy.get)
    return [
        _mtnb_extreme(get),
        _whip(get, ("mtn",), True, "MTN whips near the end of the motion."),
        Claim("MBP has the smallest torque norm over the entire motion.", best == "mbp",
              "int ||tau||^2 dt: " + ", ".join(f"{m.upper()} {v:.0f}" for m, v in
                                              energy.items()) + " N^2 m^2 s."),
    ]


def _tail_mean(result: Result, tail: float = 0.1) -> float:
    duration = float(result.meta.get("duration", result.t[-1]))
    mask = in_motion(result) & (result.t >= (1 - tail) * duration)
    return float(future_norm(result)[mask].mean())


def short_future(get: Get, get_mbp: Callable[[int], Result]) -> list[Claim]:
    mbp, ptr = _tail_mean(get_mbp(100)), _tail_mean(get("ptr"))
    return [Claim("MBP (T = 100 Ts) foresees minimal torque by the end of the motion, "
                  "unlike PTR.", mbp < 0.25 * ptr,
                  f"mean estimated ||tau|| over the last 10% of the motion: MBP {mbp:.2f} "
                  f"N m, PTR {ptr:.2f} N m (agree: MBP below a quarter of PTR).")]


def long_future(get: Get, get_mbp: Callable[[int], Result]) -> list[Claim]:
    r100, r500 = get_mbp(100), get_mbp(500)
    duration = float(r100.meta["duration"])
    inside = in_motion(r100)
    f100 = np.where(inside, future_norm(r100), 0.0)
    k = int(np.argmax(f100))
    before = f100[max(k - 1, 0)]
    whip = r100.t[k] >= (1 - WHIP_TAIL) * duration and f100[k] >= 2 * before
    f500 = future_norm(r500)[in_motion(r500)]
    t500 = r500.t[in_motion(r500)]
    peaks = segment_peaks(f500)
    half = duration / 2
    first = max((v for i, v in peaks if t500[i] < half), default=0.0)
    second = max((v for i, v in peaks if t500[i] >= half), default=0.0)
    growing = len(peaks) >= 3 and second > first
    listing = ", ".join(f"{v:.1f} N m at {t500[i]:.2f} s" for i, v in peaks)
    return [
        Claim("MBP (T = 100 Ts) estimates a sudden whip at the end of the motion.",
              bool(whip), f"largest estimate {f100[k]:.1f} N m at t = {r100.t[k]:.3f} s "
              f"(motion ends at {duration:.3f} s), jumping from {before:.1f} N m."),
        Claim("MBP (T = 500 Ts) estimates several growing peaks.", bool(growing),
              f"peaks between jumps: {listing}; largest in the first half {first:.1f}, in "
              f"the second half {second:.1f} N m (growing: at least 3 peaks and the second "
              "half higher)."),
    ]


def preview_sweep(rows: list[dict]) -> list[Claim]:
    """``rows``: the sweep's metrics, with ``preview_steps`` (see reproduce.sweep_rows)."""
    base = next(r for r in rows if r["preview_steps"] == min(r["preview_steps"] for r in rows))
    ratios = [r["peak_normalised_torque"] / base["peak_normalised_torque"] for r in rows]
    errors = [r["max_tracking_error"] for r in rows]
    broken = [r["preview_steps"] for r in rows if r["error"]]
    agrees = not broken and max(errors) < TRACKING_ORDER and 0.67 <= min(ratios) and max(ratios) <= 1.5
    return [Claim("MBP behaves similarly for previews 100 Ts <= T <= 900 Ts.", bool(agrees),
                  f"peak/limit from {min(ratios):.2f} to {max(ratios):.2f} times that at the "
                  f"shortest preview (similar: 0.67 to 1.5), max tracking error "
                  f"{max(errors):.1e} m (< {TRACKING_ORDER:g}), "
                  f"{'breakdowns at ' + str(broken) if broken else 'no breakdown'}.")]


def tracking(rows: list[dict]) -> Claim:
    worst = max(rows, key=lambda r: r["max_tracking_error"])
    return Claim("The Cartesian tracking error is of the order of 1e-4 m in all simulations.",
                 worst["max_tracking_error"] < TRACKING_ORDER,
                 f"largest: {worst['max_tracking_error']:.1e} m ({worst['scenario']}, "
                 f"{worst['method'].upper()}); threshold {TRACKING_ORDER:g} m.")


def conclusion(get: Get, methods: tuple[str, ...]) -> Claim:
    both = []
    parts = []
    for m in methods:
        values = metrics(get(m))
        bounded = max(values["over_limit_fraction"]) == 0
        rest = values["final_joint_speed_norm"] <= REST_FRACTION * values["max_joint_speed_norm"]
        parts.append(f"{m.upper()} {'bounded' if bounded else 'over'}, final ||qd|| "
                     f"{values['final_joint_speed_norm']:.2f} rad/s")
        if bounded and rest:
            both.append(m)
    return Claim("No method is stable and within the bounds at the same time (long motion).",
                 not both, "; ".join(parts) + f" (stable: final ||qd|| <= {_pct(REST_FRACTION)} of "
                 "its peak, i.e. the arm comes to rest)"
                 + (f"; both: {', '.join(b.upper() for b in both)}." if both else "."))


#: Figure kind -> scenario -> claims builder ``(get, get_mbp) -> [Claim]``.
FIGURE_FINDINGS: dict[str, dict[str, Callable]] = {
    "torque_profiles": {"short": lambda g, p: short_torque(g), "long": lambda g, p: long_torque(g)},
    "damped": {"short": lambda g, p: short_damped(g), "long": lambda g, p: long_damped(g)},
    "norms": {"short": lambda g, p: short_norms(g), "long": lambda g, p: long_norms(g)},
    "future_torque": {"short": short_future, "long": long_future},
}
