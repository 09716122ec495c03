"""Make the figures of the README and the documentation site with torquemin's own code.

    python docs/make_figures.py            # docs/img/why.png and the report figures (s)
    python docs/make_figures.py --robots   # ... and docs/img/panda_line_torque.png (~30 s,
                                           #     needs the pinocchio extra)

Every figure is simulated here and drawn by :mod:`torquemin.viz.plotting` (the functions
``torquemin reproduce`` uses), so the pictures in the docs are what the project computes
today, never pasted. ``make docs`` runs this script before ``mkdocs build``.

- ``why.png``: the report's long motion, MTN (the classic minimum torque norm) beside
  MBPBR (the bounded preview method brought to rest): torque per joint with its limits
  [N m], ``||tau||`` [N m] and ``||qd||`` [rad/s] over time [s]. MTN whips out of its
  limits at the end and is still moving fast; MBPBR stays inside and comes to rest.
- ``short_torque_profiles.png``, ``long_torque_profiles.png``: the report's six methods,
  torque per joint (report figures 1-2, top).
- ``panda_line_torque.png`` (``--robots``): every method on the Panda, from
  ``docs/real_robots_figure.py``.
- ``optimum_ratio_1000.png`` (``--study DIR``): the 1,000-motion study's integral of
  ||tau||^2 over the optimum's per method, drawn by ``torquemin summarize``.
- ``robot_studies.png`` (``--robot-studies TITLE=DIR ... --robot-optima DIR ...``): the
  Panda and xArm7 studies' runs of ``mpc``, tracking error against final speed, from
  ``docs/robot_studies_figure.py``.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Callable

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import torquemin as tm  # noqa: E402
from torquemin.viz import plotting  # noqa: E402

#: Where the figures go (beside this script, in img/).
OUT = Path(__file__).resolve().parent / "img"
#: The report's six methods, in its order.
REPORT_METHODS = ("mtn", "mtnb", "ptr", "mbp", "mtnd", "mbpd")


def why(path: Path) -> Path:
    """MTN against MBPBR on the report's long motion: torque per joint [N m] and the
    norms ``||tau||`` [N m], ``||qd||`` [rad/s] over time [s], both drawn bold."""
    scenario = tm.load_scenario("long")
    results = [tm.run_scenario(scenario, name) for name in ("mtn", "mbpbr")]
    for r in results:
        m = tm.metrics(r)
        over = max(m["over_limit_fraction"])
        print(f"long {r.method}: peak |tau| {[round(v, 1) for v in m['peak_abs_torque']]} N m, "
              f"steps over a limit {over:.1%}, final ||qd|| "
              f"{m['final_joint_speed_norm']:.3f} rad/s")
    fig = plotting.beyond([], results, clip=1.6, norm_clip=3.0,
                          title="The report's long motion: MTN whips out of its limits, "
                                "MBPBR stays inside and comes to rest")
    return plotting.save_figure(fig, path, dpi=100)


def report_profiles(scenario_name: str) -> Callable[[Path], Path]:
    """The report's six methods on one of its motions: torque per joint [N m vs s]."""
    def draw(path: Path) -> Path:
        scenario = tm.load_scenario(scenario_name)
        results = [tm.run_scenario(scenario, name) for name in REPORT_METHODS]
        fig = plotting.torque_profiles(results, title=f"{scenario_name}: the report's methods")
        return plotting.save_figure(fig, path, dpi=90)
    return draw


def panda(path: Path) -> Path:
    """Every method on the Panda (``docs/real_robots_figure.py``)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import real_robots_figure

    return real_robots_figure.main("panda_line", out=path.parent)


def panda_page(path: Path) -> Path | None:
    """The screenshot of the Panda's 3-D page (``docs/make_screenshots.py``: headless
    Chromium, the same check as the tests)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import make_screenshots

    from torquemin.viz.pagecheck import find_chromium

    if find_chromium() is None:  # keep the committed screenshot; the site still builds
        print(f"kept {path}: no chromium to take it again (apt-get install chromium, or "
              f"set TORQUEMIN_CHROMIUM)")
        return None
    if make_screenshots.main(["--png", str(path)]) != 0:
        raise SystemExit("the Panda page failed the browser check")
    return path


def study_ratio(folder: Path | None) -> Callable[[Path], Path | None]:
    """``optimum_ratio_1000.png``: ``torquemin summarize``'s figure of the 1,000-motion
    study, from its sweep folder (``torquemin sweep studies/feasible_reach_1000.toml
    --out DIR``, about two hours on 2 cores); without ``--study DIR`` the committed one
    is kept."""
    def draw(path: Path) -> Path | None:
        if folder is None:
            print(f"kept {path}: give --study DIR, the folder of "
                  "`torquemin sweep studies/feasible_reach_1000.toml --out DIR`")
            return None
        import shutil

        from torquemin.sweeps.summarize import summarize

        summarize(folder, figures=True)  # writes DIR/optimum_ratio.png
        shutil.copyfile(folder / "optimum_ratio.png", path)
        return path
    return draw


def robot_studies(panels: list[str], optima: list[Path]) -> Callable[[Path], Path | None]:
    """``robot_studies.png``: ``docs/robot_studies_figure.py`` on the sweep folders of
    ``studies/panda_reach.toml`` and ``studies/xarm7_reach.toml`` (``TITLE=DIR``, each
    plant; minutes to an hour each on 2 cores) and the folders of their optima; without
    ``--robot-studies`` the committed one is kept."""
    def draw(path: Path) -> Path | None:
        if not panels:
            print(f"kept {path}: give --robot-studies TITLE=DIR ... (sweep folders of "
                  "studies/panda_reach.toml, xarm7_reach.toml) and --robot-optima DIR ...")
            return None
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import robot_studies_figure

        pairs = [robot_studies_figure.panel(text) for text in panels]
        return robot_studies_figure.draw(pairs, robot_studies_figure.labels(optima), "mpc",
                                         path)
    return draw


#: Every figure of the README and the pages: file name in img/ -> what draws it.
FIGURES: dict[str, Callable[[Path], Path | None]] = {
    "why.png": why,
    "short_torque_profiles.png": report_profiles("short"),
    "long_torque_profiles.png": report_profiles("long"),
}
#: The figures of studies' sweep folders (``--study DIR``, ``--robot-studies``).
STUDY_FIGURES = ("optimum_ratio_1000.png", "robot_studies.png")
#: The figures that need the pinocchio extra (``--robots``).
ROBOT_FIGURES: dict[str, Callable[[Path], Path | None]] = {"panda_line_torque.png": panda,
                                                    "panda_3d.png": panda_page}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robots", action="store_true",
                        help="also the Panda figures (need the pinocchio extra, npm's three and "
                             "chromium; ~1 min)")
    parser.add_argument("--study", type=Path, default=None,
                        help="the sweep folder of studies/feasible_reach_1000.toml "
                             "(for optimum_ratio_1000.png)")
    parser.add_argument("--robot-studies", nargs="*", default=[], metavar="TITLE=DIR",
                        help="sweep folders of the Panda and xArm7 studies, one panel each "
                             "(for robot_studies.png)")
    parser.add_argument("--robot-optima", nargs="*", default=[], type=Path, metavar="DIR",
                        help="folders whose optimal rows label those motions")
    parser.add_argument("--out", type=Path, default=OUT, help="output folder")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    todo = dict(FIGURES, **(ROBOT_FIGURES if args.robots else {}),
                **{"optimum_ratio_1000.png": study_ratio(args.study),
                   "robot_studies.png": robot_studies(args.robot_studies, args.robot_optima)})
    assert set(STUDY_FIGURES) <= set(todo)
    for name, draw in todo.items():
        written = draw(args.out / name)
        if written is not None:
            print(f"wrote {written}")


if __name__ == "__main__":
    main()
