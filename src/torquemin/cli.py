"""The ``torquemin`` command line: a thin layer over the library.

Errors a user can fix print one line and exit with status 2, without a traceback.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, List, Optional

import typer

from torquemin.errors import (MissingDependency, NumericalBreakdown, TorqueminError,
                              UserInputError)

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_show_locals=False,
                  help="Torque-optimal redundancy resolution for robot manipulators.")


def parse_params(items: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` strings to a dict; values read as TOML scalars (numbers, true/false,
    or bare strings)."""
    import tomllib

    params: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise UserInputError(f"expected KEY=VALUE, got {item!r}", field="--param")
        try:
            value = tomllib.loads(f"v = {raw.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw.strip()
        if key.strip() in params:
            raise UserInputError(f"{key.strip()!r} is given twice; give each parameter once",
                                 field="--param")
        params[key.strip()] = value
    return params


def _check_out(out: Path, create: bool = True) -> Path:
    """Create ``out`` (if needed; else only check it could be) and check it is
    writable, before any work is done."""
    from torquemin._files import check_writable

    return check_writable(out, field_name="--out", create=create)


PLANT_HELP = ("What advances the state: model (the report's eq. 9 on the method's own "
              "model) or mujoco (MuJoCo applies the torque); default: the scenario's \\[plant] table.")


@app.command()
def run(
    scenario: str = typer.Option(..., "--scenario", "-s",
                                 help="Shipped scenario name (see `scenarios`) or a TOML path."),
    method: str = typer.Option(..., "--method", "-m", help="Method name (see `methods`)."),
    param: List[str] = typer.Option([], "--param", "-p",
                                    help="Method parameter KEY=VALUE; repeatable."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object of metrics."),
    out: Optional[Path] = typer.Option(None, "--out", "-o",
                                       help="Save result.npz, a torque figure and (URDF "
                                            "robots) a 3-D page here."),
    plant: Optional[str] = typer.Option(None, "--plant", help=PLANT_HELP),
) -> None:
    """Run one simulation and print its metrics."""
    from torquemin.methods import make_method
    from torquemin.core.metrics import metrics
    from torquemin.scenarios.run import run_scenario, scenario_plant
    from torquemin.scenarios import load_scenario
    from torquemin.viz.table import metrics_table

    params = parse_params(param)
    loaded = load_scenario(scenario)
    make_method(method, **params)  # refuse a bad method or parameter before any output
    chosen = scenario_plant(loaded, plant)  # and a bad or missing plant
    if out is not None:
        out = _check_out(out)
    result = run_scenario(loaded, method, params, plant=chosen)
    if result.steps == 0:  # broke down at the first step: nothing to measure
        raise NumericalBreakdown(result.error)
    values = metrics(result)
    if out is not None:
        from torquemin.viz.plotting import save_torque_profile

        from torquemin._files import path_under

        stem = f"{values['scenario']}_{result.method}"
        result.save(path_under(out, f"{stem}.npz", field="name"))
        save_torque_profile(result, path_under(out, f"{stem}_torque.png", field="name"))
        page = _write_page3d(out, values["scenario"], [result], loaded.robot,
                             method=result.method)
    if as_json:
        typer.echo(json.dumps(values))
    else:
        typer.echo(f"{values['scenario']} / {result.method} {result.meta['params'] or ''}")
        typer.echo(metrics_table({k: v for k, v in values.items()
                                  if k not in ("scenario", "method")}))
        if out is not None:
            typer.echo(f"saved {out / (stem + '.npz')} and {out / (stem + '_torque.png')}"
                       + (f" and the 3-D page {page}" if page else ""))
    if result.error:
        raise NumericalBreakdown(result.error)


def _write_page3d(out: Path, scenario: str, results: list, robot, **options) -> Path | None:
    """The 3-D page of URDF runs (none for a robot without meshes); without three.js a
    warning, since the run's other outputs are written."""
    from torquemin.viz.page3d import ThreeNotFoundError, write_scenario_page

    try:
        return write_scenario_page(out, scenario, results, robot, **options)
    except ThreeNotFoundError as exc:
        typer.echo(f"3-D page skipped: {exc}", err=True)
        return None


@app.command()
def compare(
    scenario: str = typer.Option(..., "--scenario", "-s",
                                 help="Shipped scenario name or a TOML path."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON list of metrics."),
    plant: Optional[str] = typer.Option(None, "--plant", help=PLANT_HELP),
    out: Optional[Path] = typer.Option(None, "--out", "-o",
                                       help="Write the 3-D page of every method here "
                                            "(URDF robots with meshes)."),
) -> None:
    """Run every method on one scenario and print one table."""
    from tqdm import tqdm

    from torquemin.methods import METHODS
    from torquemin.core.metrics import metrics
    from torquemin.scenarios import load_scenario
    from torquemin.scenarios.run import run_scenario, scenario_plant
    from torquemin.viz.table import compare_table, render

    loaded = load_scenario(scenario)
    chosen = scenario_plant(loaded, plant)
    if out is not None:
        out = _check_out(out)
    rows, errors, skipped, results = [], [], [], []
    for name in tqdm(METHODS, desc=f"compare {loaded.name}", unit="method",
                     disable=as_json or not sys.stderr.isatty(), leave=False):
        try:
            result = run_scenario(loaded, name, plant=chosen)
        except MissingDependency as exc:  # e.g. mbpb without DAQP: the others still run
            skipped.append((name, exc))
            continue
        if result.error:
            errors.append(f"{name}: {result.error}")
        if result.steps:  # a run that broke down at its first step has no row
            rows.append(metrics(result))
            results.append(result)
    if skipped and not rows:
        raise skipped[0][1]
    for name, exc in skipped:
        typer.echo(f"{name} skipped: {exc}", err=True)
    page = _write_page3d(out, loaded.name, results, loaded.robot) if out is not None else None
    if as_json:
        typer.echo(json.dumps(rows))
        return
    typer.echo(f"scenario {loaded.name}: {loaded.description}")
    typer.echo(compare_table(rows))
    if getattr(chosen, "independent", False):
        typer.echo(f"\nplant {chosen.name} ({getattr(chosen, 'integrator', '')}): realised "
                   "against commanded joint acceleration")
        typer.echo(render(["method", "max ||qdd_realised - qdd|| [rad/s^2]", "max err [m]"],
                          [[r["method"], r["max_acceleration_mismatch"],
                            r["max_tracking_error"]] for r in rows]))
    if page is not None:
        typer.echo(f"\nwrote the 3-D page {page}")
    for line in errors:
        typer.echo(line, err=True)


def _list_written(summary) -> None:
    typer.echo(f"wrote {len(summary.files)} files under {summary.root} in "
               f"{summary.seconds:.1f} s:")
    for path in summary.files:
        typer.echo(f"  {path}")


@app.command()
def reproduce(
    out: Path = typer.Option(Path("results"), "--out", "-o", help="Output folder."),
    no_video: bool = typer.Option(False, "--no-video", help="Skip the videos."),
    scenario: List[str] = typer.Option(["short", "long"], "--scenario", "-s",
                                       help="Scenario name or TOML path; repeatable."),
    jobs: Optional[int] = typer.Option(None, "--jobs", "-j", min=1,
                                       help="Worker processes (default: up to 2 cores)."),
    optimal: bool = typer.Option(
        False, "--optimal", help="Also run mbpb and mbpbd, solve the bounded (at-rest) "
        "whole-motion optima and add the comparison table and figures (needs "
        "torquemin\\[optimal])."),
) -> None:
    """Reproduce the report's study: every run, figure, video, table and report.html."""
    from torquemin.report.reproduce import reproduce as run_study

    summary = run_study(out, scenario, video=not no_video, optimal=optimal, workers=jobs,
                        progress=sys.stderr.isatty())
    _list_written(summary)


@app.command()
def plot(
    result_dir: Path = typer.Argument(..., help="An output folder of `reproduce`."),
    video: bool = typer.Option(False, "--video", help="Render the videos again too."),
    jobs: Optional[int] = typer.Option(None, "--jobs", "-j", min=1,
                                       help="Worker processes (default: up to 2 cores)."),
) -> None:
    """Redraw every figure and table of a `reproduce` folder from its saved results."""
    from torquemin.report.reproduce import plot as replot

    _list_written(replot(result_dir, video=video, workers=jobs, progress=sys.stderr.isatty()))


@app.command()
def methods() -> None:
    """List the methods, with their parameters and report defaults."""
    import dataclasses

    from torquemin.methods import METHODS

    for name, cls in METHODS.items():
        params = ", ".join(f"{f.name}={f.default}" for f in dataclasses.fields(cls.Params))
        typer.echo(f"{name:6s} {cls.description}" + (f"  [{params}]" if params else ""))


@app.command()
def scenarios() -> None:
    """List the shipped scenarios."""
    from torquemin.scenarios import list_scenarios

    for name, description in list_scenarios().items():
        typer.echo(f"{name:12s} {description}")


@app.command()
def sweep(
    study: Path = typer.Argument(..., help="Study TOML file (see studies/smoke.toml)."),
    out: Path = typer.Option(..., "--out", "-o", help="Results folder (created; reruns resume)."),
    workers: Optional[int] = typer.Option(
        None, "--workers", "-w", help="Local worker processes (default: the CPUs; 0 runs "
        "in this process)."),
    scheduler: Optional[str] = typer.Option(
        None, "--scheduler", help="Dask scheduler address tcp://HOST:PORT instead of "
        "local workers."),
    keep_series: bool = typer.Option(False, "--keep-series",
                                     help="Also save each run's time series (.npz)."),
    max_runs: Optional[int] = typer.Option(None, "--max-runs",
                                           help="Stop after this many new runs."),
    yes: bool = typer.Option(False, "--yes", help="Run a study larger than the cap of "
                             "runs (see the error that names it)."),
    jit: bool = typer.Option(False, "--jit", help="Compile each optimum's NLP to C with "
                             "gcc first (about a minute a motion on a 7-joint robot; a "
                             "hard motion's solve then runs several times faster)."),
    screen: Optional[bool] = typer.Option(
        None, "--screen/--no-screen", help="Label a motion from the optimum's coarse "
        "stage (20 control steps a knot) when IPOPT finds it infeasible or runs out of "
        "iterations there, on motions of at least 25 such knots: seconds instead of its "
        "whole cascade of fine-grid solves (minutes); default: screen."),
    retry_failed: bool = typer.Option(False, "--retry-failed", help="Compute again the "
                                      "runs of the folder that raised or broke down (after "
                                      "an upgrade that mends them); the new row is kept."),
    plant: Optional[str] = typer.Option(
        None, "--plant", help="What advances the state in every run: model (eq. 9) or "
        "mujoco (MuJoCo applies the torque); default: the study's \\[plant] table. A "
        "folder holds one plant."),
) -> None:
    """Run every (motion, method, parameters) combination of a study into one table."""
    from torquemin.sweeps.study import load_study
    from torquemin.sweeps.sweep import run_sweep

    loaded = load_study(study, plant=plant)
    typer.echo(f"study {loaded.name}: {loaded.run_count} runs ({len(loaded.motions)} "
               f"motions x {len(loaded.method_sets)} method sets)", err=True)
    report = run_sweep(loaded, out, workers=workers, scheduler=scheduler,
                       keep_series=keep_series, max_runs=max_runs,
                       progress=sys.stderr.isatty(), confirm=yes, jit=jit,
                       screen=screen, retry_failed=retry_failed)
    typer.echo(report.summary())
    if report.interrupted:
        raise typer.Exit(130)


@app.command()
def summarize(
    folder: Path = typer.Argument(..., help="A results folder written by `sweep`."),
    as_json: bool = typer.Option(False, "--json",
                                 help="Print the summary as one JSON object instead."),
) -> None:
    """Summarise a sweep: a table per method and parameters, and figures, into FOLDER."""
    import json

    from torquemin.sweeps.summarize import summarize as summarize_folder

    summary = summarize_folder(folder)
    for line in summary.warnings:
        typer.echo(line, err=True)
    if as_json:
        typer.echo(json.dumps(summary.as_json(), indent=1))
        return
    typer.echo(summary.text())
    typer.echo("wrote " + ", ".join(str(p) for p in summary.files + summary.figures))


@app.command()
def rerun(
    folder: Path = typer.Argument(..., help="A results folder written by `sweep`."),
    run_id: str = typer.Argument(..., help="The run's id (column run_id; see summary.html)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object of metrics."),
    out: Optional[Path] = typer.Option(None, "--out", "-o",
                                       help="Save result.npz, a torque figure and (URDF "
                                            "robots) a 3-D page here."),
) -> None:
    """Simulate one run of a sweep folder again, alone, and print its metrics."""
    from torquemin.core.metrics import metrics
    from torquemin.sweeps.rerun import rerun as rerun_one
    from torquemin.viz.table import metrics_table

    if out is not None:
        out = _check_out(out)
    run, result, robot = rerun_one(folder, run_id)
    if result.steps == 0:
        raise NumericalBreakdown(result.error)
    values = metrics(result)
    if out is not None:
        from torquemin.viz.plotting import save_torque_profile

        result.save(out / f"{run_id}.npz")
        save_torque_profile(result, out / f"{run_id}_torque.png")
        _write_page3d(out, run.motion.motion_id, [result], robot, method=run.method)
    if as_json:
        typer.echo(json.dumps(dict(values, run_id=run_id, params=run.params)))
    else:
        typer.echo(f"{run_id}: motion {run.motion.motion_id} / {run.method} {run.params or ''}")
        typer.echo(metrics_table({k: v for k, v in values.items()
                                  if k not in ("scenario", "method")}))
    if result.error:
        raise NumericalBreakdown(result.error)


@app.command()
def optimal(
    scenario: str = typer.Option(..., "--scenario", "-s",
                                 help="Shipped scenario name or a TOML path (the planar arm or a "
                                      "URDF robot)."),
    bounds: bool = typer.Option(False, "--bounds", help="Keep every torque in its limits, "
                                "and each joint in its position and velocity limits."),
    rest: bool = typer.Option(False, "--rest", help="End at rest (qd = 0 at the last sample)."),
    tube: Optional[float] = typer.Option(None, "--tube",
                                         help="Task tube half-width, in m (default 2e-3; a "
                                              "pose's error is in m and rad)."),
    exact: bool = typer.Option(False, "--exact",
                               help="Exact task f(q_k) = x_d(t_k) instead of the tube."),
    objective: str = typer.Option("energy", "--objective",
                                  help="energy (sum ||tau||^2 Ts), weighted (W of MTNB) or "
                                       "peak (smallest limit scaling, by bisection)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object of metrics."),
    out: Optional[Path] = typer.Option(None, "--out", "-o",
                                       help="Save result.npz and a torque figure here."),
    jit: bool = typer.Option(False, "--jit",
                             help="Compile the NLP to C with gcc first (about a minute "
                                  "on a 7-joint robot; its solve then runs several times "
                                  "faster)."),
) -> None:
    """The whole-motion optimum (CasADi + IPOPT): print its metrics and IPOPT's status."""
    from torquemin.core.metrics import metrics
    from torquemin.optimal import solve_optimal
    from torquemin.viz.table import metrics_table

    from torquemin.optimal import DEFAULT_TUBE

    if exact and tube is not None:
        raise UserInputError("give either --exact or --tube, not both", field="--tube")
    from torquemin.scenarios import load_scenario

    load_scenario(scenario)  # refuse a bad scenario before anything is written
    if out is not None:
        out = _check_out(out, create=False)  # created when the result is saved
    from torquemin.optimal import SolverSettings

    result = solve_optimal(scenario, bounds=bounds, rest=rest, objective=objective,
                           tube=None if exact else (DEFAULT_TUBE if tube is None else tube),
                           settings=SolverSettings(jit=jit))
    values = metrics(result)
    summary = {key: result.meta[key] for key in (
        "label", "ipopt_status", "optimal", "objective", "constraint_violation",
        "ipopt_iterations", "solve_seconds", "build_seconds")}
    if "margin" in result.meta:
        summary["margin"] = result.meta["margin"]
    if out is not None:
        from torquemin.viz.plotting import save_torque_profile

        from torquemin._files import path_under

        stem = f"{values['scenario']}_optimal"
        result.save(path_under(out, f"{stem}.npz", field="name"))
        save_torque_profile(result, path_under(out, f"{stem}_torque.png", field="name"))
    if as_json:
        typer.echo(json.dumps(dict(values, optimal=summary)))
    else:
        typer.echo(f"{values['scenario']} / optimal ({summary['label']})")
        typer.echo(f"IPOPT: {summary['ipopt_status']}"
                   + ("" if summary["optimal"] else "  (not an optimum)")
                   + f", {summary['ipopt_iterations']} iterations, constraint violation "
                     f"{summary['constraint_violation']:.2e}, solve {summary['solve_seconds']:.1f} s"
                     f" + build {summary['build_seconds']:.1f} s")
        if "margin" in summary:
            m = summary["margin"]
            typer.echo(f"limit scaling: feasible at s = {m['feasible']:.4g}, not found "
                       f"feasible at s = {m['infeasible']:.4g}")
        typer.echo(metrics_table({k: v for k, v in values.items()
                                  if k not in ("scenario", "method", "step_time_us_median")}))
        if out is not None:
            typer.echo(f"saved {out / (stem + '.npz')} and {out / (stem + '_torque.png')}")


@app.command("optimal-table")
def optimal_table(
    scenario: List[str] = typer.Option(["short", "long"], "--scenario", "-s",
                                       help="Scenarios (repeatable)."),
    tube: Optional[float] = typer.Option(None, "--tube",
                                         help="Task tube half-width of the optima, in m "
                                              "(default 2e-3)."),
    as_json: bool = typer.Option(False, "--json", help="Print the rows as JSON."),
    study: Optional[Path] = typer.Option(
        None, "--study", help="A `reproduce` folder: solve its scenarios' optima into its "
        "runs/ and add the table to its results.md and report.html (ignores --scenario)."),
) -> None:
    """Every method against the bounded whole-motion optima: a markdown table."""
    from torquemin.optimal import DEFAULT_TUBE
    from torquemin.report.reproduce import add_optima_to_study
    from torquemin.report.comparison import (comparison, comparison_markdown,
                                             study_comparison_rows)

    tube = DEFAULT_TUBE if tube is None else tube
    if study is not None:
        from torquemin.report.folder import ReportFolder

        written = add_optima_to_study(study, tube=tube)
        rows = study_comparison_rows(ReportFolder.open(study))
        typer.echo(json.dumps(rows) if as_json else comparison_markdown(rows))
        if not as_json:
            typer.echo("wrote " + ", ".join(str(p) for p in written))
        return
    rows = comparison(scenario, tube=tube)
    typer.echo(json.dumps(rows) if as_json else comparison_markdown(rows))


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the app, turning user errors into one line and exit status 2
    (usage errors are typer's own, also status 2)."""
    try:
        code = app(args=argv, prog_name="torquemin", standalone_mode=False)
    except SystemExit as exc:
        return int(exc.code or 0) if not isinstance(exc.code, str) else 1
    except typer.TyperException as exc:  # click's usage errors (typer vendors click)
        if type(exc).__name__ == "NoArgsIsHelpError":  # the bare command: its help
            typer.echo(exc.format_message())
            return 0
        message = " ".join(exc.format_message().split())
        ctx = getattr(exc, "ctx", None)
        hint = f" (see `{ctx.command_path} --help`)" if ctx is not None else ""
        typer.echo(f"error: {message}{hint}", err=True)
        return int(getattr(exc, "exit_code", 2))
    except typer.Abort:
        typer.echo("interrupted", err=True)
        return 130
    except UserInputError as exc:
        typer.echo(f"error: {exc}", err=True)
        return 2
    except NumericalBreakdown as exc:
        typer.echo(f"error: {exc}", err=True)
        return 1
    except TorqueminError as exc:  # e.g. a sweep whose worker processes died
        typer.echo(f"error: {exc}", err=True)
        return 1
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        return 130
    return code if isinstance(code, int) else 0


if __name__ == "__main__":
    sys.exit(main())
