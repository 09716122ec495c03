"""One self-contained HTML page that replays a URDF robot's motion in 3-D.

:func:`write_robot_page` writes a single ``.html`` file that works offline (no network,
no server): three.js, the robot's meshes and every frame are inside it. The page shows

- the robot's visual meshes (from its URDF, through Pinocchio's visual
  ``GeometryModel``; vertices quantised to 16 bits and optionally decimated by vertex
  clustering), each link coloured by the normalised torque ``|tau_i| / limit_i`` of the
  joint that drives it (grey-blue 0, amber 0.5, orange 1, red above the limit);
- a ring around each joint whose speed is over its limit (when ``speed_over`` is given);
- the end-effector path of every run (the selected one bold, traced up to the current
  time) and the desired path (dashed);
- a time slider, play/pause at real time (frames resampled to ``fps``), a run selector
  with each run's name and caption, a colour legend and per-joint torque bars.

three.js is read at run time from an installed npm package ``three`` (found through
``three_dir``, the ``TORQUEMIN_THREE_DIR`` environment variable, ``node_modules/three``
at the root of the source checkout (``make install`` runs ``npm ci`` there, pinned by
``package-lock.json``) or in the working directory) and inlined; the ES modules are
rewritten into one classic script so that the page needs no module loading.

:func:`write_robot_page` takes plain arrays (:class:`Run3D`); :func:`write_results_page`
converts torquemin :class:`~torquemin.core.result.Result` objects of one URDF robot
(a :class:`~torquemin.robots.pinocchio.PinocchioRobot`, duck-typed: ``urdf_path``,
``joint_names``, optionally ``velocity_limits``) and finds its meshes.

The page reads an optional URL fragment: ``#t=0.5&run=2&paused`` starts at t = 0.5 s on
the third run, paused (used by the headless screenshot test); ``&lite`` turns off
antialiasing and shadows (faster in software GL).
"""

from __future__ import annotations

import base64
import html
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from torquemin._files import path_under, write_atomic
from torquemin._optional import require
from torquemin.errors import MissingDependency

if TYPE_CHECKING:
    from torquemin.core.result import Result

__all__ = ["Run3D", "write_robot_page", "write_results_page", "run_from_result",
           "torque_ratio", "speed_over", "mesh_source", "find_three", "three_script",
           "ThreeNotFoundError", "NoMeshes", "REPO_ROOT", "page_path",
           "write_scenario_page"]

#: The root of the source checkout this module lies in (``src/torquemin/viz/``), where
#: ``npm ci`` installs ``node_modules/three``.
REPO_ROOT = Path(__file__).resolve().parents[3]

#: Distinct colours of the runs' end-effector paths and selector buttons.
RUN_COLOURS = ("#1f77b4", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#7f7f7f",
               "#bcbd22", "#393b79", "#637939", "#843c39", "#5254a3")

#: Colour scale of |tau|/limit: (value, colour) stops; above 1 the page uses OVER_COLOUR.
TORQUE_STOPS = ((0.0, "#b0bec5"), (0.5, "#ffd54f"), (1.0, "#fb8c00"))
OVER_COLOUR = "#e00000"
BASE_COLOUR = "#8d969e"  # links no joint of the runs drives (the base)


class NoMeshes(ValueError):
    """The URDF gives no visual geometry that loads (none declared, or mesh files
    missing): there is nothing to draw."""


class ThreeNotFoundError(MissingDependency):
    """three.js (the npm package ``three``) is not installed where the page looks."""

    def __init__(self, message: str):
        super().__init__(message, field="three.js")


@dataclass
class Run3D:
    """One run (method) of the motion.

    Attributes
    ----------
    name : short name shown on the selector (e.g. the method).
    caption : one line shown under the selector.
    t : (N,) sample times [s].
    q : (N, n) joint positions [rad, or m for prismatic joints], columns in the order
        of ``joint_names_or_model``.
    torque_ratio : (N, n) |tau_i| / limit_i (may exceed 1).
    speed_over : (N, n) bool, joint i over its velocity limit, or None.
    ee_path : (N, 3) end-effector position [m], or None.
    desired_path : (N, 3) desired end-effector position [m], or None.
    """

    name: str
    caption: str
    t: np.ndarray
    q: np.ndarray
    torque_ratio: np.ndarray
    speed_over: np.ndarray | None = None
    ee_path: np.ndarray | None = None
    desired_path: np.ndarray | None = None

    def checked(self, n: int) -> "Run3D":
        t = np.asarray(self.t, float).ravel()
        N = t.size
        if N < 1:
            raise ValueError(f"run {self.name!r}: t is empty")
        if N > 1 and np.any(np.diff(t) < 0):
            raise ValueError(f"run {self.name!r}: t must be non-decreasing")

        def arr(x, shape, what, dtype=float):
            if x is None:
                return None
            a = np.asarray(x, dtype)
            if a.shape != shape:
                raise ValueError(f"run {self.name!r}: {what} has shape {a.shape}, need {shape}")
            return a

        return Run3D(str(self.name), str(self.caption), t, arr(self.q, (N, n), "q"),
                     arr(self.torque_ratio, (N, n), "torque_ratio"),
                     arr(self.speed_over, (N, n), "speed_over", bool),
                     arr(self.ee_path, (N, 3), "ee_path"),
                     arr(self.desired_path, (N, 3), "desired_path"))


# ------------------------------------------------------------------ three.js
def _candidate_three_dirs(three_dir):
    if three_dir is not None:
        yield Path(three_dir)
        return
    env = os.environ.get("TORQUEMIN_THREE_DIR")
    if env:
        yield Path(env)
        return
    yield REPO_ROOT / "node_modules" / "three"
    yield Path.cwd() / "node_modules" / "three"


def find_three(three_dir: str | os.PathLike | None = None) -> Path:
    """The folder of the installed npm package ``three``; raises
    :class:`ThreeNotFoundError` naming the package when there is none."""
    tried = []
    for folder in _candidate_three_dirs(three_dir):
        tried.append(str(folder))
        pkg = folder / "package.json"
        if pkg.is_file():
            try:
                if json.loads(pkg.read_text()).get("name") == "three":
                    return folder
            except (OSError, ValueError):
                pass
    raise ThreeNotFoundError(
        "the 3-D page needs three.js, the npm package `three`, which was not found "
        f"(looked in {', '.join(tried)}); install it with `npm install three` (or "
        f"`npm ci` in {REPO_ROOT}), or point TORQUEMIN_THREE_DIR at its folder")


_IMPORT = re.compile(r"^import\s*\{([^}]*)\}\s*from\s*['\"]([^'\"]+)['\"]\s*;?", re.M)
_EXPORT_FROM = re.compile(r"^export\s*\{([^}]*)\}\s*from\s*['\"]([^'\"]+)['\"]\s*;?", re.M)
_EXPORT = re.compile(r"^export\s*\{([^}]*)\}\s*;?", re.M)


def _names(spec: str):
    for part in spec.split(","):
        part = part.strip()
        if part:
            a, _, b = part.partition(" as ")
            yield a.strip(), (b or a).strip()


def _module_as_function(source: str, modules: dict[str, str], label: str) -> str:
    """A flat ES module (named imports and export lists only) as a classic-script
    expression ``(function(){...; return {exports}})()``; ``modules`` maps import
    specifiers to the JS variables holding those modules."""
    def module_var(spec):
        if spec not in modules:
            raise ThreeNotFoundError(f"{label}: cannot inline the import of {spec!r}")
        return modules[spec]

    exports: list[str] = []

    def on_import(m):
        pairs = ", ".join(a if a == b else f"{a}: {b}" for a, b in _names(m.group(1)))
        return f"const {{ {pairs} }} = {module_var(m.group(2))};"

    def on_export_from(m):
        var = module_var(m.group(2))
        exports.extend(f"{b}: {var}.{a}" for a, b in _names(m.group(1)))
        return ""

    def on_export(m):
        exports.extend(a if a == b else f"{b}: {a}" for a, b in _names(m.group(1)))
        return ""

    body = _IMPORT.sub(on_import, source)
    body = _EXPORT_FROM.sub(on_export_from, body)
    body = _EXPORT.sub(on_export, body)
    left = re.search(r"^\s*(import|export)\b[^(]", body, re.M)
    if left or "import.meta" in body:
        raise ThreeNotFoundError(f"{label}: has module syntax this inliner does not handle; "
                                 "use another version of the npm package `three`")
    return ("(function () {\n'use strict';\n" + body + "\nreturn { " + ", ".join(exports)
            + " };\n})()")


def three_script(three_dir: str | os.PathLike | None = None) -> str:
    """Classic-script JavaScript defining ``THREE`` (with ``THREE.OrbitControls``), read
    from the installed npm package ``three``."""
    root = find_three(three_dir)
    build = root / "build"
    parts = []
    core = next((build / n for n in ("three.core.min.js", "three.core.js")
                 if (build / n).is_file()), None)
    module = next((build / n for n in ("three.module.min.js", "three.module.js")
                   if (build / n).is_file()), None)
    if core is not None and module is not None:  # r170+: core + renderer modules
        core_map = {f"./{core.name}": "__THREE_CORE"}
        parts.append("const __THREE_CORE = "
                     + _module_as_function(core.read_text(encoding="utf-8"), {}, core.name)
                     + ";")
        parts.append("const THREE = "
                     + _module_as_function(module.read_text(encoding="utf-8"), core_map,
                                           module.name) + ";")
    elif module is not None:  # one ES module
        parts.append("const THREE = " + _module_as_function(
            module.read_text(encoding="utf-8"), {}, module.name) + ";")
    elif (build / "three.min.js").is_file():  # old UMD build, defines window.THREE
        parts.append((build / "three.min.js").read_text(encoding="utf-8"))
    else:
        raise ThreeNotFoundError(f"{root} has no build/three.module.js nor build/three.min.js; "
                                 "reinstall the npm package `three`")
    orbit = root / "examples" / "jsm" / "controls" / "OrbitControls.js"
    if not orbit.is_file():
        raise ThreeNotFoundError(f"{orbit} is missing; reinstall the npm package `three`")
    parts.append("THREE.OrbitControls = " + _module_as_function(
        orbit.read_text(encoding="utf-8"), {"three": "THREE"}, orbit.name)
        + ".OrbitControls;")
    license_ = root / "LICENSE"
    head = ""
    if license_.is_file():
        head = "/* three.js, " + json.loads((root / "package.json").read_text()).get(
            "version", "?") + ", MIT license:\n" + license_.read_text().replace("*/", "* /") + "*/\n"
    return head + "\n".join(parts)


# ------------------------------------------------------------------ meshes
def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


def _cluster(V: np.ndarray, F: np.ndarray, cell: float):
    """Vertex-clustering decimation: vertices snapped to a grid of ``cell`` [m] merge
    (at their mean); degenerate and duplicate triangles go."""
    if cell > 0:
        keys = np.floor(V / cell).astype(np.int64)
        _, inv = np.unique(keys, axis=0, return_inverse=True)
    else:
        _, inv = np.unique(V, axis=0, return_inverse=True)
    inv = inv.ravel()
    n = inv.max() + 1
    counts = np.bincount(inv, minlength=n)[:, None]
    W = np.zeros((n, 3))
    np.add.at(W, inv, V)
    W /= counts
    G = inv[F]
    keep = (G[:, 0] != G[:, 1]) & (G[:, 1] != G[:, 2]) & (G[:, 0] != G[:, 2])
    G = G[keep]
    # drop duplicate triangles (same vertex set and winding start)
    idx = np.argmin(G, axis=1)
    rolled = np.stack([G[np.arange(len(G)), (idx + k) % 3] for k in range(3)], axis=1)
    _, first = np.unique(rolled, axis=0, return_index=True)
    G = G[np.sort(first)]
    used = np.unique(G)
    remap = np.full(n, -1, np.int64)
    remap[used] = np.arange(used.size)
    return W[used], remap[G]


def _mesh_arrays(geometry, scale):
    """Vertices (V, 3) and triangles (F, 3) of a coal BVH/convex geometry, or None."""
    try:
        V = np.array(geometry.vertices(), float).reshape(-1, 3)
        nt = geometry.num_tris
        F = np.empty((nt, 3), np.int64)
        for i in range(nt):
            tri = geometry.tri_indices(i)
            F[i] = (tri[0], tri[1], tri[2])
    except (AttributeError, TypeError, RuntimeError):
        return None
    return V * np.asarray(scale, float)[None, :], F


def _primitive(geometry):
    """(kind, parameters) for coal primitives the page draws with three.js shapes."""
    kind = type(geometry).__name__
    if kind == "Box":
        return "box", [float(x) * 2 for x in geometry.halfSide]
    if kind == "Sphere":
        return "sphere", [float(geometry.radius)]
    if kind == "Cylinder":
        return "cylinder", [float(geometry.radius), float(geometry.halfLength) * 2]
    if kind == "Capsule":
        return "capsule", [float(geometry.radius), float(geometry.halfLength) * 2]
    return None


def _encode_mesh(V, F, cell):
    V, F = _cluster(V, F, cell)
    lo, hi = V.min(axis=0), V.max(axis=0)
    span = np.where(hi - lo > 0, hi - lo, 1.0)
    Q = np.round((V - lo) / span * 65535).astype("<u2")
    index = F.astype("<u2" if len(V) < 65536 else "<u4")
    return {"kind": "mesh", "lo": lo.tolist(), "span": span.tolist(), "pos": _b64(Q),
            "index": _b64(index), "wide": bool(len(V) >= 65536), "nv": int(len(V)),
            "nt": int(len(F))}


# ------------------------------------------------------------------ frames
def _frame_times(runs, fps):
    end = max(r.t[-1] - r.t[0] for r in runs)
    n = int(np.floor(end * fps + 1e-9)) + 1
    times = np.arange(n) / fps
    if times[-1] < end - 1e-9:
        times = np.append(times, end)
    return times


def _binned(rel_t, values, times, fps, reducer):
    """Per frame, ``reducer`` (max or any) of the samples within half a frame of it;
    the nearest sample where none is."""
    edges = np.concatenate([[-np.inf], (times[:-1] + times[1:]) / 2, [np.inf]])
    out = np.empty((times.size, values.shape[1]), values.dtype)
    k = np.searchsorted(edges, rel_t, side="right") - 1
    for f in range(times.size):
        sel = values[k == f]
        if sel.size:
            out[f] = reducer(sel, axis=0)
        else:
            out[f] = values[min(np.searchsorted(rel_t, times[f]), rel_t.size - 1)]
    return out


def _joint_columns(model, names):
    """Joint ids of the full model for each column name."""
    ids = []
    for name in names:
        if not model.existJointName(name):
            raise ValueError(f"joint {name!r} of the runs is not in the URDF")
        j = model.getJointId(name)
        if model.joints[j].nv != 1 or model.joints[j].nq not in (1, 2):
            raise ValueError(f"joint {name!r} has {model.joints[j].nq} coordinates; "
                             "the page handles one-coordinate joints (and continuous ones)")
        ids.append(j)
    return ids


def _round(a, digits=5):
    return np.round(np.asarray(a, float), digits).ravel().tolist()


# ------------------------------------------------------------------ the page
def write_robot_page(path: str | os.PathLike, *, urdf_path: str | os.PathLike,
                     package_dirs: str | os.PathLike | Sequence[str | os.PathLike] | None,
                     joint_names_or_model: Any, runs: Sequence[Run3D], title: str = "",
                     fps: float = 30.0, mesh_cell: float = 0.003,
                     geometry: str = "visual", ring_radius: float | None = None,
                     three_dir: str | os.PathLike | None = None,
                     max_path_points: int = 2000) -> Path:
    """Write the page and return its path.

    ``joint_names_or_model``: the names of the columns of every run's ``q`` (in order),
    or a Pinocchio model whose one-coordinate joints, in order, are those columns (e.g.
    a reduced model with the gripper fingers locked). URDF joints not among them stay at
    zero. ``package_dirs``: folders that ``package://`` mesh paths resolve in.
    ``mesh_cell`` [m]: vertex-clustering cell for decimation (0: only merge equal
    vertices). ``geometry``: "visual" or "collision" meshes. ``ring_radius`` [m] of the
    speed markers (default: from the robot's size). ``three_dir``: folder of the npm
    package ``three`` (default: searched, see :func:`find_three`)."""
    pin = require("pinocchio", "the 3-D page", "pinocchio", field="robot.kind")
    if not runs:
        raise ValueError("need at least one run")
    if fps <= 0:
        raise ValueError("fps must be positive")
    js_three = three_script(three_dir)  # fail early, before the heavy work
    if isinstance(joint_names_or_model, pin.Model):
        m = joint_names_or_model
        names = [m.names[j] for j in range(1, m.njoints) if m.joints[j].nv == 1]
    else:
        names = [str(x) for x in joint_names_or_model]
    n = len(names)
    runs = [r.checked(n) for r in runs]

    if package_dirs is None:
        dirs = []
    elif isinstance(package_dirs, (str, os.PathLike)):
        dirs = [str(package_dirs)]
    else:
        dirs = [str(d) for d in package_dirs]
    gtype = {"visual": pin.GeometryType.VISUAL,
             "collision": pin.GeometryType.COLLISION}[geometry]
    try:
        model, geom = pin.buildModelsFromUrdf(str(urdf_path), dirs, geometry_types=gtype)
    except (ValueError, RuntimeError, OSError) as exc:  # e.g. a mesh file not found
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise NoMeshes(f"{urdf_path}: its {geometry} geometry does not load ({first})") from None
    if not geom.ngeoms:
        raise NoMeshes(f"{urdf_path} declares no {geometry} geometry")
    data = model.createData()
    gdata = pin.GeometryData(geom)
    cols = _joint_columns(model, names)
    col_of_joint = {j: i for i, j in enumerate(cols)}

    # Meshes (shared between geometry objects that use the same file) and the column
    # of the nearest driven joint at or above each object.
    shapes, shape_of_key, objects = [], {}, []
    for obj in geom.geometryObjects:
        key = (obj.meshPath, tuple(np.round(obj.meshScale, 9)), type(obj.geometry).__name__)
        prim = _primitive(obj.geometry)
        if key not in shape_of_key or prim is not None:
            if prim is not None:
                shape = {"kind": prim[0], "params": prim[1]}
            else:
                arrays = _mesh_arrays(obj.geometry, obj.meshScale)
                if arrays is None:
                    continue
                shape = _encode_mesh(*arrays, mesh_cell)
            shape_of_key[key] = len(shapes)
            shapes.append(shape)
        j, col = obj.parentJoint, -1
        while j > 0:
            if j in col_of_joint:
                col = col_of_joint[j]
                break
            j = model.parents[j]
        colour = [float(c) for c in obj.meshColor]
        objects.append({"name": obj.name, "shape": shape_of_key[key], "col": col,
                        "rgba": colour, "gid": geom.getGeometryId(obj.name)})

    times = _frame_times(runs, fps)
    q_full = pin.neutral(model)
    payload_runs = []
    lo_all, hi_all = np.full(3, np.inf), np.full(3, -np.inf)
    for r in runs:
        rel = r.t - r.t[0]
        qf = np.stack([np.interp(times, rel, r.q[:, i]) for i in range(n)], axis=1)
        ratio = _binned(rel, np.abs(r.torque_ratio), times, fps, np.max)
        over = (_binned(rel, r.speed_over, times, fps, np.any) if r.speed_over is not None
                else np.zeros((times.size, n), bool))
        poses, joints = [], []
        for f in range(times.size):
            q = q_full.copy()
            for i, j in enumerate(cols):
                k = model.joints[j].idx_q
                if model.joints[j].nq == 2:  # continuous: (cos, sin) of the angle
                    q[k:k + 2] = np.cos(qf[f, i]), np.sin(qf[f, i])
                else:
                    q[k] = qf[f, i]
            pin.forwardKinematics(model, data, q)
            pin.updateGeometryPlacements(model, data, geom, gdata)
            pin.computeJointJacobians(model, data, q)
            for o in objects:
                M = gdata.oMg[o["gid"]]
                poses.append(np.concatenate([M.translation,
                                             pin.Quaternion(M.rotation).coeffs()]))
                lo_all = np.minimum(lo_all, M.translation)
                hi_all = np.maximum(hi_all, M.translation)
            for j in cols:
                Jj = pin.getJointJacobian(model, data, j, pin.ReferenceFrame.WORLD)
                v = model.joints[j].idx_v
                axis = Jj[3:, v] if np.linalg.norm(Jj[3:, v]) > 1e-9 else Jj[:3, v]
                axis = axis / max(np.linalg.norm(axis), 1e-12)
                joints.append(np.concatenate([data.oMi[j].translation, axis]))
        entry = {"name": r.name, "caption": r.caption, "end": float(rel[-1]),
                 "poses": _round(np.array(poses), 5),
                 "joints": _round(np.array(joints), 4),
                 "ratio": _round(ratio, 3), "over": over.astype(int).ravel().tolist(),
                 "peak": float(np.max(np.abs(r.torque_ratio))) if r.torque_ratio.size else 0.0,
                 "any_over": bool(r.speed_over is not None and r.speed_over.any())}
        step = max(1, int(np.ceil(rel.size / max_path_points)))
        sel = np.unique(np.r_[np.arange(0, rel.size, step), rel.size - 1])
        entry["path_t"] = _round(rel[sel], 4)
        if r.ee_path is not None:
            entry["ee"] = _round(r.ee_path[sel], 5)
            lo_all = np.minimum(lo_all, r.ee_path.min(axis=0))
            hi_all = np.maximum(hi_all, r.ee_path.max(axis=0))
        if r.desired_path is not None:
            entry["desired"] = _round(r.desired_path[sel], 5)
        payload_runs.append(entry)

    size = float(np.max(hi_all - lo_all)) if np.all(np.isfinite(hi_all)) else 1.0
    size = max(size, 0.2)
    payload = {
        "title": title, "fps": fps, "times": _round(times, 5), "joint_names": names,
        "shapes": shapes, "objects": objects, "runs": payload_runs,
        "bounds": [lo_all.tolist(), hi_all.tolist()],
        "ring_radius": float(ring_radius) if ring_radius else 0.075 * size,
        "run_colours": list(RUN_COLOURS), "stops": [list(s) for s in TORQUE_STOPS],
        "over_colour": OVER_COLOUR, "base_colour": BASE_COLOUR,
        "has_speed": any(r.speed_over is not None for r in runs),
    }
    data_json = json.dumps(payload, separators=(",", ":")).replace("</", "<\\/")
    page = (_TEMPLATE.replace("%TITLE%", html.escape(title or "robot motion"))
            .replace("%THREE%", js_three.replace("</script", "<\\/script"))
            .replace("%DATA%", data_json)
            .replace("%APP%", _APP))
    return write_atomic(path, page)


# ------------------------------------------------------------------ from results
def torque_ratio(result: Result) -> np.ndarray:
    """(N, n) ``|tau_i| / limit_i`` of a result, the limit on the side ``tau_i`` is on
    (``torque_upper`` for tau >= 0, ``-torque_lower`` below) [-]; 1 is at the limit."""
    tau = np.asarray(result.tau, float)
    limit = np.where(tau >= 0, np.asarray(result.torque_upper, float),
                     -np.asarray(result.torque_lower, float))
    return np.abs(tau) / np.where(limit > 0, limit, np.inf)


def speed_over(result: Result, robot: Any) -> np.ndarray | None:
    """(N, n) bool: joint i over its velocity limit ``|qd_i| > v_i`` [rad/s], from the
    robot's ``velocity_limits`` (``None`` when it has none; a missing, non-positive or
    infinite entry is no limit)."""
    limits = getattr(robot, "velocity_limits", None)
    if limits is None:
        return None
    limits = np.asarray(limits, float).reshape(-1)
    qd = np.asarray(result.qd, float)
    if limits.size != qd.shape[1]:
        return None
    limits = np.where(np.isfinite(limits) & (limits > 0), limits, np.inf)
    if not np.isfinite(limits).any():
        return None
    return np.abs(qd) > limits


def _positions(x: np.ndarray | None, n: int) -> np.ndarray | None:
    """The first three columns of a task series as (N, 3) positions [m] (a planar task's
    two padded with z = 0)."""
    if x is None:
        return None
    x = np.asarray(x, float)
    if x.ndim != 2 or x.shape[0] != n:
        return None
    if x.shape[1] >= 3:
        return x[:, :3]
    return np.hstack([x, np.zeros((n, 3 - x.shape[1]))])


def run_caption(result: Result, robot: Any) -> str:
    """One line about a run: peak |tau|/limit, joints over their speed limit, largest
    tracking error, and the breakdown that stopped it, if any."""
    ratio = torque_ratio(result)
    parts = [f"peak |tau|/limit {ratio.max():.2f}" if ratio.size else "no steps"]
    over = speed_over(result, robot)
    if over is not None:
        parts.append(f"{int(over.any(axis=0).sum())} joint(s) over their speed limit")
    qd = np.abs(np.asarray(result.qd, float))
    if qd.size:
        parts.append(f"max |qd| {qd.max():.3g} rad/s")
    if np.size(result.tracking_error):
        parts.append(f"max tracking error {1e3 * np.max(result.tracking_error):.3g} mm")
    if result.error:
        parts.append(f"stopped: {result.error}")
    return " \u00b7 ".join(parts)


def run_from_result(result: Result, robot: Any, *, name: str | None = None,
                    caption: str | None = None) -> Run3D:
    """A :class:`Run3D` from a torquemin result of ``robot``: q [rad], |tau|/limit,
    the speed-limit flags (:func:`speed_over`), the end-effector path from the first
    three columns of ``x`` and the desired one from ``x_desired`` [m]."""
    n = result.t.size
    return Run3D(name=name or result.method,
                 caption=run_caption(result, robot) if caption is None else caption,
                 t=result.t, q=result.q, torque_ratio=torque_ratio(result),
                 speed_over=speed_over(result, robot),
                 ee_path=_positions(result.x, n), desired_path=_positions(result.x_desired, n))


def mesh_source(robot: Any) -> tuple[Path, list[str]] | None:
    """``(URDF file, package folders)`` where the meshes of ``robot`` are found, or
    ``None`` for a robot without a URDF file (the planar arm, a generated URDF). The
    package folders are the URDF's ancestors, so that ``package://name/...`` resolves
    for a package laid out as ``.../name/...`` (example-robot-data's share folder)."""
    path = getattr(robot, "urdf_path", None)
    if path is None or not Path(path).is_file():
        return None
    path = Path(path).resolve()
    return path, [str(p) for p in list(path.parents)[:6]]


def write_results_page(path: str | os.PathLike, results: Sequence[Result], robot: Any, *,
                       title: str = "", names: Sequence[str] | None = None,
                       captions: Sequence[str] | None = None,
                       **options: Any) -> Path | None:
    """Write the 3-D page of ``results`` (runs of ``robot``, switchable in the page)
    to ``path`` and return it; ``None`` (nothing written) when the robot has no URDF
    file with meshes (:func:`mesh_source`). ``names``/``captions``: per run (default:
    the method and :func:`run_caption`). ``options`` go to :func:`write_robot_page`.
    Raises :class:`ThreeNotFoundError` when three.js is not installed."""
    source = mesh_source(robot)
    if source is None or not results:
        return None
    urdf, dirs = source
    runs = [run_from_result(r, robot, name=None if names is None else names[i],
                            caption=None if captions is None else captions[i])
            for i, r in enumerate(results)]
    try:
        return write_robot_page(path, urdf_path=urdf, package_dirs=dirs,
                                joint_names_or_model=list(robot.joint_names), runs=runs,
                                title=title, **options)
    except NoMeshes:
        return None


def page_path(out: str | os.PathLike, scenario: str, method: str | None = None) -> Path:
    """Where a 3-D page goes in the folder ``out``: ``<scenario>_<method>_3d.html`` for
    one run, ``<scenario>_compare_3d.html`` for several methods (refused when the
    names would lead outside ``out``)."""
    return path_under(out, f"{scenario}_{method}_3d.html" if method else
                      f"{scenario}_compare_3d.html", field="scenario")


def write_scenario_page(out: str | os.PathLike, scenario: str, results: Sequence[Result],
                        robot: Any, *,
                        method: str | None = None, names: Sequence[str] | None = None,
                        captions: Sequence[str] | None = None,
                        description: str = "") -> Path | None:
    """The 3-D page of ``results`` (runs of one scenario on ``robot``) in the folder
    ``out`` under :func:`page_path`; ``method`` names the single run of a ``run``
    page (else the page is the comparison of all of them). Returns the path, or ``None``
    for a robot without meshes. Raises :class:`ThreeNotFoundError` without three.js."""
    if mesh_source(robot) is None:
        return None
    what = method if method else f"{len(results)} methods"
    title = f"{getattr(robot, 'name', 'robot')}, scenario {scenario}: {what}"
    if description:
        title += f" ({description})"
    return write_results_page(page_path(out, scenario, method), results, robot, title=title,
                              names=names, captions=captions)


_TEMPLATE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>%TITLE%</title>
<style>
html,body{margin:0;height:100%;overflow:hidden;background:#eef1f4;
  font:13px/1.35 system-ui,-apple-system,"Segoe UI",Roboto,Helvetica,Arial,sans-serif;color:#1d2329}
#view{position:absolute;inset:0}
.panel{position:absolute;background:rgba(255,255,255,.9);border-radius:8px;
  box-shadow:0 1px 6px rgba(0,0,0,.18);padding:10px 12px}
#top{left:12px;top:12px;max-width:560px}
#top h1{font-size:16px;margin:0 0 6px}
#runs button{font:inherit;margin:0 4px 4px 0;padding:3px 10px;border-radius:14px;cursor:pointer;
  border:2px solid var(--c);background:#fff;color:#1d2329}
#runs button.on{background:var(--c);color:#fff;font-weight:600}
#caption{margin:2px 0 6px;color:#38424b}
#method{font-weight:700}
#bar{left:12px;right:12px;bottom:12px;display:flex;align-items:center;gap:12px}
#play{font:inherit;font-size:15px;width:38px;height:30px;border-radius:6px;border:1px solid #9aa;
  background:#fff;cursor:pointer}
#slider{flex:1}
#time{font-variant-numeric:tabular-nums;min-width:190px;text-align:right}
#legend{right:12px;top:12px;width:230px}
#legend h2{font-size:13px;margin:0 0 6px}
#scale{display:flex;align-items:stretch;height:14px}
#grad{flex:1;border-radius:3px 0 0 3px}
#overbox{width:34px;border-radius:0 3px 3px 0;color:#fff;font-size:10px;text-align:center;line-height:14px}
#ticks{display:flex;justify-content:space-between;margin-right:34px;font-size:11px;color:#555}
#ring{margin-top:6px;font-size:12px}
#ring span{display:inline-block;width:12px;height:12px;border:3px solid #ff00d4;border-radius:50%;
  vertical-align:-4px;margin-right:6px;box-shadow:0 0 6px #ff00d4}
#joints{margin-top:8px}
.j{display:flex;align-items:center;gap:6px;font-size:11px;margin:2px 0}
.j .n{width:58px;overflow:hidden;white-space:nowrap;text-overflow:ellipsis;color:#444}
.j .b{flex:1;height:9px;background:#e3e7ea;border-radius:2px;position:relative;overflow:hidden}
.j .b i{position:absolute;left:0;top:0;bottom:0}
.j .b u{position:absolute;top:0;bottom:0;border-left:1px dashed #333;left:66.6%}
.j .v{width:40px;text-align:right;font-variant-numeric:tabular-nums}
.j .s{width:12px;color:#ff00d4;font-weight:700}
#nogl{position:absolute;left:50%;top:50%;transform:translate(-50%,-50%);display:none}
</style></head>
<body data-status="loading">
<div id="view"></div>
<div id="top" class="panel"><h1 id="title"></h1><div id="runs"></div>
<div><span id="method"></span> &mdash; <span id="caption"></span></div></div>
<div id="legend" class="panel"><h2>|&tau;<sub>i</sub>| / limit<sub>i</sub> (link colour)</h2>
<div id="scale"><div id="grad"></div><div id="overbox">&gt;1</div></div>
<div id="ticks"><span>0</span><span>0.5</span><span>1</span></div>
<div id="ring"><span></span>joint over its speed limit</div>
<div id="joints"></div></div>
<div id="bar" class="panel"><button id="play" title="play / pause (space)">&#9658;</button>
<input id="slider" type="range" min="0" value="0" step="1"><span id="time"></span></div>
<div id="nogl" class="panel">This page needs WebGL.</div>
<script>
window.__pageErrors = [];
function __pageError(text) {
  window.__pageErrors.push(String(text));
  document.body.dataset.errors = window.__pageErrors.join(' | ');
}
window.addEventListener('error', function (e) { __pageError(e.message || e); });
window.addEventListener('unhandledrejection', function (e) { __pageError(e.reason); });
(function () {
  const original = console.error;
  console.error = function () {
    __pageError(Array.prototype.join.call(arguments, ' '));
    return original.apply(console, arguments);
  };
})();
</script>
<script>%THREE%</script>
<script type="application/json" id="page-data">%DATA%</script>
<script>%APP%</script>
</body></html>
"""

_APP = r"""
(function () {
'use strict';
const D = JSON.parse(document.getElementById('page-data').textContent);
const $ = (id) => document.getElementById(id);
const nF = D.times.length, nJ = D.joint_names.length, nO = D.objects.length;
document.title = D.title || document.title;
$('title').textContent = D.title || 'robot motion';

// ---- colour scale
const stops = D.stops.map(([v, c]) => [v, new THREE.Color(c)]);
const overC = new THREE.Color(D.over_colour);
function ratioColour(r, out) {
  if (r > 1) return out.copy(overC);
  for (let k = 1; k < stops.length; k++) {
    if (r <= stops[k][0]) {
      const a = (r - stops[k - 1][0]) / (stops[k][0] - stops[k - 1][0]);
      return out.copy(stops[k - 1][1]).lerp(stops[k][1], Math.max(0, a));
    }
  }
  return out.copy(stops[stops.length - 1][1]);
}
$('grad').style.background = 'linear-gradient(to right,' +
  D.stops.map(([v, c]) => c + ' ' + (v * 100) + '%').join(',') + ')';
$('overbox').style.background = D.over_colour;
if (!D.has_speed) $('ring').style.display = 'none';

// ---- renderer, scene, camera (#lite: no antialiasing nor shadows, for software GL)
const lite = new URLSearchParams(location.hash.slice(1)).has('lite');
let renderer;
try {
  renderer = new THREE.WebGLRenderer({antialias: !lite, preserveDrawingBuffer: true});
} catch (e) {
  $('nogl').style.display = 'block'; document.body.dataset.status = 'no-webgl'; return;
}
renderer.setPixelRatio(lite ? 1 : Math.min(window.devicePixelRatio || 1, 2));
renderer.setSize(window.innerWidth, window.innerHeight);
renderer.shadowMap.enabled = !lite;
$('view').appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color('#eef1f4');
const [lo, hi] = D.bounds;
const centre = new THREE.Vector3((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (lo[2] + hi[2]) / 2);
const size = Math.max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], 0.2);
const camera = new THREE.PerspectiveCamera(40, window.innerWidth / window.innerHeight,
                                           size / 100, size * 100);
camera.up.set(0, 0, 1);
camera.position.set(centre.x + 1.2 * size, centre.y - 1.55 * size, centre.z + 0.75 * size);
const lookAt = centre.clone().add(new THREE.Vector3(0, 0, 0.12 * size));
const controls = new THREE.OrbitControls(camera, renderer.domElement);
controls.target.copy(lookAt);
controls.update();

scene.add(new THREE.HemisphereLight(0xffffff, 0x8a8f96, 1.6));
const sun = new THREE.DirectionalLight(0xffffff, 2.2);
sun.position.set(centre.x + size, centre.y - 0.6 * size, centre.z + 2.5 * size);
sun.target.position.copy(centre);
sun.castShadow = true;
sun.shadow.mapSize.set(2048, 2048);
const sc = sun.shadow.camera; sc.left = sc.bottom = -1.5 * size; sc.right = sc.top = 1.5 * size;
sc.near = size * 0.1; sc.far = size * 8;
scene.add(sun, sun.target);
const fill = new THREE.DirectionalLight(0xffffff, 0.6);
fill.position.set(centre.x - 2 * size, centre.y + size, centre.z + size);
scene.add(fill);

// floor at the lowest point (or z = 0 when the robot stands on it)
const floorZ = Math.min(0, lo[2]) - 1e-3;
const gridSize = Math.ceil(size * 3 * 2) / 2;
const grid = new THREE.GridHelper(gridSize, Math.round(gridSize / 0.1), 0x8c96a0, 0xc9d0d6);
grid.rotation.x = Math.PI / 2; grid.position.set(0, 0, floorZ);
scene.add(grid);
const floor = new THREE.Mesh(new THREE.PlaneGeometry(gridSize, gridSize),
                             new THREE.ShadowMaterial({opacity: 0.18}));
floor.position.z = floorZ - 1e-4; floor.receiveShadow = true;
scene.add(floor);
const axes = new THREE.AxesHelper(size * 0.12); axes.position.z = floorZ + 1e-3; scene.add(axes);

// ---- meshes
function b64(s, Type) {
  const bin = atob(s), buf = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) buf[i] = bin.charCodeAt(i);
  return new Type(buf.buffer);
}
const geometries = D.shapes.map((s) => {
  let g;
  if (s.kind === 'mesh') {
    const q = b64(s.pos, Uint16Array), p = new Float32Array(q.length);
    for (let i = 0; i < q.length; i++) p[i] = s.lo[i % 3] + s.span[i % 3] * q[i] / 65535;
    g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.BufferAttribute(p, 3));
    g.setIndex(new THREE.BufferAttribute(b64(s.index, s.wide ? Uint32Array : Uint16Array), 1));
    g.computeVertexNormals();
  } else if (s.kind === 'box') {
    g = new THREE.BoxGeometry(...s.params);
  } else if (s.kind === 'sphere') {
    g = new THREE.SphereGeometry(s.params[0], 24, 16);
  } else {  // cylinder / capsule along z
    g = s.kind === 'capsule' ? new THREE.CapsuleGeometry(s.params[0], s.params[1], 8, 24)
                             : new THREE.CylinderGeometry(s.params[0], s.params[0], s.params[1], 32);
    g.rotateX(Math.PI / 2);
  }
  return g;
});
const meshes = D.objects.map((o) => {
  const mat = new THREE.MeshStandardMaterial({color: D.base_colour, metalness: 0.05,
                                              roughness: 0.5, side: THREE.DoubleSide});
  const m = new THREE.Mesh(geometries[o.shape], mat);
  m.castShadow = true; m.matrixAutoUpdate = true;
  scene.add(m);
  return m;
});

// ---- speed rings
const rings = [];
for (let j = 0; j < nJ; j++) {
  const r = D.ring_radius;
  const ring = new THREE.Mesh(new THREE.TorusGeometry(r, r * 0.11, 12, 48),
    new THREE.MeshBasicMaterial({color: 0xff00d4, transparent: true, opacity: 0.9,
                                 depthTest: false}));
  ring.renderOrder = 10; ring.visible = false;
  const glow = new THREE.Mesh(new THREE.TorusGeometry(r, r * 0.3, 8, 48),
    new THREE.MeshBasicMaterial({color: 0xff00d4, transparent: true, opacity: 0.25,
                                 depthTest: false, depthWrite: false}));
  glow.renderOrder = 9; ring.add(glow);
  scene.add(ring); rings.push(ring);
}

// ---- paths: tubes (WebGL lines are one pixel wide), indexed segment by segment so
// that a draw range shows the part traced so far
const runColours = D.runs.map((_, i) => new THREE.Color(D.run_colours[i % D.run_colours.length]));
function tube(flat, radius, sides) {
  const n = flat.length / 3, pos = new Float32Array(n * sides * 3), idx = [];
  const p = (i) => new THREE.Vector3(flat[3 * i], flat[3 * i + 1], flat[3 * i + 2]);
  const t = new THREE.Vector3(), a = new THREE.Vector3(), b = new THREE.Vector3();
  let prevA = null;
  for (let i = 0; i < n; i++) {
    t.subVectors(p(Math.min(i + 1, n - 1)), p(Math.max(i - 1, 0)));
    if (t.lengthSq() < 1e-18) t.set(1, 0, 0);
    t.normalize();
    if (prevA) a.copy(prevA).addScaledVector(t, -prevA.dot(t));  // transport the normal
    if (!prevA || a.lengthSq() < 1e-8) {
      a.set(0, 0, 1).cross(t); if (a.lengthSq() < 1e-8) a.set(0, 1, 0).cross(t);
    }
    a.normalize(); b.crossVectors(t, a); prevA = a.clone();
    const c = p(i);
    for (let k = 0; k < sides; k++) {
      const ang = 2 * Math.PI * k / sides, o = (i * sides + k) * 3;
      pos[o] = c.x + radius * (Math.cos(ang) * a.x + Math.sin(ang) * b.x);
      pos[o + 1] = c.y + radius * (Math.cos(ang) * a.y + Math.sin(ang) * b.y);
      pos[o + 2] = c.z + radius * (Math.cos(ang) * a.z + Math.sin(ang) * b.z);
    }
  }
  for (let i = 0; i + 1 < n; i++) for (let k = 0; k < sides; k++) {
    const a0 = i * sides + k, a1 = i * sides + (k + 1) % sides, b0 = a0 + sides, b1 = a1 + sides;
    idx.push(a0, b0, a1, a1, b0, b1);
  }
  const g = new THREE.BufferGeometry();
  g.setAttribute('position', new THREE.BufferAttribute(pos, 3));
  g.setIndex(idx); g.computeVertexNormals();
  return g;
}
const pathLines = D.runs.map((r, i) => {
  if (!r.ee) return null;
  const g = tube(r.ee, size * 0.005, 8);
  const faint = new THREE.Mesh(g, new THREE.MeshBasicMaterial(
    {color: runColours[i], transparent: true, opacity: 0.3, depthWrite: false}));
  const bold = new THREE.Mesh(g.clone(), new THREE.MeshStandardMaterial(
    {color: runColours[i], roughness: 0.4}));
  scene.add(faint, bold);
  return {faint, bold, sides: 8};
});
let desiredLine = null;
const dsrc = D.runs.find((r) => r.desired);
if (dsrc) {
  desiredLine = new THREE.Mesh(tube(dsrc.desired, size * 0.0022, 6),
    new THREE.MeshBasicMaterial({color: 0x222222, transparent: true, opacity: 0.8}));
  scene.add(desiredLine);
}
const tip = new THREE.Mesh(new THREE.SphereGeometry(size * 0.009, 20, 14),
                           new THREE.MeshStandardMaterial({color: 0x111111}));
const target = new THREE.Mesh(new THREE.SphereGeometry(size * 0.007, 16, 12),
  new THREE.MeshBasicMaterial({color: 0xffffff, transparent: true, opacity: 0.5,
                               depthTest: false}));
target.renderOrder = 5;
scene.add(tip, target);

// ---- overlay: run buttons and joint bars
let run = 0, frame = 0, playing = true, clock = 0;
D.runs.forEach((r, i) => {
  const b = document.createElement('button');
  b.textContent = r.name; b.title = r.caption + '  (key ' + (i + 1) + ')';
  b.style.setProperty('--c', D.run_colours[i % D.run_colours.length]);
  b.onclick = () => selectRun(i);
  $('runs').appendChild(b);
});
const bars = D.joint_names.map((name, j) => {
  const row = document.createElement('div'); row.className = 'j';
  row.innerHTML = '<span class="n"></span><span class="b"><i></i><u></u></span>' +
                  '<span class="v"></span><span class="s"></span>';
  row.querySelector('.n').textContent = name.replace(/^.*?(joint|Joint)_?/, 'j') || name;
  row.querySelector('.n').title = name;
  $('joints').appendChild(row);
  return {fill: row.querySelector('i'), val: row.querySelector('.v'), spd: row.querySelector('.s')};
});
const slider = $('slider'); slider.max = String(nF - 1);

function selectRun(i) {
  run = i;
  [...$('runs').children].forEach((b, k) => b.classList.toggle('on', k === i));
  $('method').textContent = D.runs[i].name;
  $('caption').textContent = D.runs[i].caption;
  pathLines.forEach((p, k) => { if (p) { p.bold.visible = k === i; p.faint.visible = true; } });
  show(frame);
}

const tmpC = new THREE.Color(), zAxis = new THREE.Vector3(0, 0, 1), ax = new THREE.Vector3();
function show(f) {
  frame = Math.max(0, Math.min(nF - 1, f));
  const R = D.runs[run], t = D.times[frame];
  for (let o = 0; o < nO; o++) {
    const k = (frame * nO + o) * 7, p = R.poses, m = meshes[o], col = D.objects[o].col;
    m.position.set(p[k], p[k + 1], p[k + 2]);
    m.quaternion.set(p[k + 3], p[k + 4], p[k + 5], p[k + 6]);
    if (col >= 0) ratioColour(R.ratio[frame * nJ + col], m.material.color);
    m.material.emissive.set(col >= 0 && R.ratio[frame * nJ + col] > 1 ? 0x550000 : 0x000000);
  }
  for (let j = 0; j < nJ; j++) {
    const k = (frame * nJ + j) * 6, J = R.joints, on = R.over[frame * nJ + j] === 1;
    rings[j].visible = on;
    if (on) {
      rings[j].position.set(J[k], J[k + 1], J[k + 2]);
      rings[j].quaternion.setFromUnitVectors(zAxis, ax.set(J[k + 3], J[k + 4], J[k + 5]));
    }
    const r = R.ratio[frame * nJ + j];
    bars[j].fill.style.width = (Math.min(r, 1.5) / 1.5 * 100) + '%';
    bars[j].fill.style.background = '#' + ratioColour(r, tmpC).getHexString();
    bars[j].val.textContent = r.toFixed(2);
    bars[j].spd.textContent = on ? '\u21bb' : '';
    bars[j].spd.title = on ? 'over the speed limit' : '';
  }
  // paths traced up to t
  const P = pathLines[run];
  let idx = 0;
  if (R.path_t) { while (idx + 1 < R.path_t.length && R.path_t[idx + 1] <= t + 1e-9) idx++; }
  if (P) {
    P.bold.geometry.setDrawRange(0, idx * P.sides * 6);
    tip.visible = true; tip.position.fromArray(R.ee, 3 * idx);
  } else tip.visible = false;
  if (R.desired) { target.visible = true; target.position.fromArray(R.desired, 3 * idx); }
  else target.visible = false;
  slider.value = String(frame);
  const ended = t > R.end + 1e-9 ? '  (run ended at ' + R.end.toFixed(3) + ' s)' : '';
  $('time').textContent = 't = ' + t.toFixed(3) + ' s / ' + D.times[nF - 1].toFixed(3) + ' s' + ended;
}

function setPlaying(p) { playing = p; $('play').innerHTML = p ? '&#10074;&#10074;' : '&#9658;'; }
$('play').onclick = () => { if (!playing && frame >= nF - 1) clock = 0; setPlaying(!playing); };
slider.oninput = () => { setPlaying(false); clock = D.times[+slider.value]; show(+slider.value); };
window.addEventListener('keydown', (e) => {
  if (e.target.tagName === 'INPUT' && e.key !== ' ') return;
  if (e.key === ' ') { e.preventDefault(); $('play').onclick(); }
  else if (e.key === 'ArrowRight') { setPlaying(false); clock = D.times[Math.min(frame + 1, nF - 1)]; show(frame + 1); }
  else if (e.key === 'ArrowLeft') { setPlaying(false); clock = D.times[Math.max(frame - 1, 0)]; show(frame - 1); }
  else if (/^[1-9]$/.test(e.key) && +e.key <= D.runs.length) selectRun(+e.key - 1);
});
window.addEventListener('resize', () => {
  camera.aspect = window.innerWidth / window.innerHeight; camera.updateProjectionMatrix();
  renderer.setSize(window.innerWidth, window.innerHeight);
});

// URL fragment: #t=0.5&run=1&paused
const h = new URLSearchParams(location.hash.slice(1));
if (h.has('run')) run = Math.max(0, Math.min(D.runs.length - 1, +h.get('run') || 0));
if (h.has('t')) clock = +h.get('t') || 0;
if (h.has('paused')) playing = false;
setPlaying(playing);
const frameAt = (tt) => Math.min(nF - 1, Math.round(tt * D.fps));
frame = frameAt(clock);
selectRun(run);

let last = performance.now(), renders = 0;
function loop(now) {
  const dt = Math.min((now - last) / 1000, 0.25); last = now;
  if (playing) {
    clock += dt;
    if (clock > D.times[nF - 1] + 0.5) clock = 0;  // loop after a short rest
    const f = frameAt(Math.min(clock, D.times[nF - 1]));
    if (f !== frame) show(f);
  }
  const pulse = 0.75 + 0.25 * Math.sin(now / 120);
  rings.forEach((r) => { r.material.opacity = pulse; });
  controls.update();
  renderer.render(scene, camera);
  if (++renders === 2) document.body.dataset.status = 'rendered';
  requestAnimationFrame(loop);
}
requestAnimationFrame(loop);
})();
"""
