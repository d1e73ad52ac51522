"""``msk view``: one self-contained HTML page that shows a robot, a session/1 file or a run/1 file in 3-D.

The page is meshcat's viewer (the Pinocchio ecosystem's three.js viewer, shipped inside the ``meshcat`` Python
package as ``viewer/dist/main.min.js``) inlined into the page, the static scene as meshcat commands
(msgpack, the same commands meshcat's Python client sends over its websocket), and per frame the numbers
msk computed (:mod:`msk.report.view_scene`): joint frame placements, muscle polylines, forces.  A small
script places them at the chosen time and draws the player (play/pause, speed, time slider, event marks),
the joint sliders of the robot view and the colour bar.  The page loads nothing: no network address appears
in it (:func:`network_addresses` checks it) and it opens from ``file://``.

* robot view: the skeleton at its neutral pose with its frames, every muscle path, the wrap obstacles and the
  joint ranges; a slider per joint degree of freedom (a spherical joint has three: two swing components and
  the twist).  The sliders step through poses msk computed in advance (:func:`~msk.report.view_scene.slider_dofs`):
  every combination of slider values (a grid of at most ``POSE_BUDGET`` poses), or, for robots with too many
  sliders for a grid, each slider alone with the others at neutral.
* session view: a replay of the recorded poses, and the cloud of covered poses (the end of each link at
  every sample, up to ``CLOUD_POINTS`` samples).
* run view: a replay at the measured pose, a translucent ghost at the reference pose, muscles coloured by
  the measured force (a colour bar in newtons); injections, the fault, QP fallbacks, overruns and the start
  of every repetition are marked on the time bar.

``view.html#t=SECONDS`` opens paused at that time.
"""

from __future__ import annotations

import base64
import html
import json
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from msk.core.errors import DataFileError, InputError
from msk.model.robot import Robot
from msk.report.view_scene import POSE_BUDGET, Poses, Scene, build_scene, compute_poses, slider_dofs, slider_poses

Array = NDArray[np.float64]

#: Replay frames per second of robot time when neither --fps nor --decimate is given.
DEFAULT_FPS = 25.0
#: With the default --fps, a longer file is decimated further so that the replay holds at most this many
#: frames (the page stays small; give --fps or --decimate to choose yourself).
MAX_DEFAULT_FRAMES = 3000
#: QP fallbacks or overruns closer than this [s] are one mark on the time bar.
MERGE_GAP = 0.5
#: Samples of a session drawn in the cloud of covered poses.
CLOUD_POINTS = 20000

_SCHEME = re.compile(r"\b[a-zA-Z][a-zA-Z0-9+.-]*://")

# Muscle colours of the robot and session views (matplotlib's tab10), and the force colour map (viridis).
_PALETTE = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
            "#17becf"]


def network_addresses(text: str) -> list[str]:
    """Every ``scheme://`` in ``text`` (a page must hold none: it would be a reference to a network
    address)."""
    return sorted({m.group(0) for m in _SCHEME.finditer(text)})


def _viewer_js() -> tuple[str, str]:
    """meshcat's bundled viewer script, made offline, and a one-line notice of what it bundles.

    Two strings of the bundle are changed, each checked to occur exactly as expected: the XHTML namespace
    literal becomes ``document.documentElement.namespaceURI`` (the same string in an HTML page), and the
    default websocket address of ``Viewer.connect`` becomes an error (the page never connects)."""
    dist = resources.files("meshcat") / "viewer" / "dist"
    try:
        js = (dist / "main.min.js").read_text(encoding="utf-8")
    except OSError as e:  # pragma: no cover - a broken meshcat install
        raise DataFileError(Path(str(dist)), f"cannot read meshcat's viewer bundle main.min.js: {e}") from e
    ns = '"http://www.w3.org/1999/xhtml"'
    ws = "`ws://${location.host}`"
    if js.count(ns) < 1 or js.count(ws) != 1:
        raise DataFileError(Path(str(dist / "main.min.js")),
                            "meshcat's viewer bundle is not the one msk view knows (its namespace and websocket "
                            "strings changed); install meshcat 0.3.x")
    js = js.replace(ns, "document.documentElement.namespaceURI")
    js = js.replace(ws, '(()=>{throw new Error("msk view: an offline page has no server to connect to")})()')
    js = js.replace("</script", "<\\/script")
    left = network_addresses(js)
    if left:
        raise DataFileError(Path(str(dist / "main.min.js")), f"meshcat's viewer bundle refers to {left}")
    try:
        third = json.loads((dist / "main.min.js.THIRD_PARTY_LICENSES.json").read_text(encoding="utf-8"))
        parts = ", ".join(f"{d.get('name')} {d.get('version')} ({d.get('license')})" for d in third)
    except (OSError, ValueError):
        parts = "three.js (MIT) and others"
    import importlib.metadata

    try:
        version = importlib.metadata.version("meshcat")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover
        version = "?"
    notice = (f"meshcat {version} viewer (MIT), bundling {parts}; the license texts ship with the meshcat Python "
              "package (viewer/dist/main.min.js.LICENSE.txt, main.min.js.THIRD_PARTY_LICENSES.json)")
    return js, notice


# ---- arrays for the page ---------------------------------------------------------------------------------
def _b64(a: NDArray[Any], dtype: str) -> dict[str, Any]:
    arr = np.ascontiguousarray(a, dtype={"f4": np.float32, "f8": np.float64, "i2": np.int16}[dtype])
    return {"dtype": dtype, "b64": base64.b64encode(arr.tobytes()).decode("ascii")}


def _quantized(points: Array) -> tuple[dict[str, Any], list[float], float]:
    """Points (..., 3) [m] as int16 steps of ``step`` [m] about ``offset``: at most 1/32000 of the extent off
    (well under a pixel)."""
    flat = points.reshape(-1, 3)
    if flat.size == 0:
        return _b64(np.zeros(0), "i2"), [0.0, 0.0, 0.0], 1.0
    lo, hi = flat.min(axis=0), flat.max(axis=0)
    offset = 0.5 * (lo + hi)
    step = float(max((hi - lo).max() / 2.0 / 32000.0, 1e-9))
    q = np.round((flat - offset) / step).astype(np.int16)
    return _b64(q, "i2"), offset.tolist(), step


def _poses_data(p: Poses) -> dict[str, Any]:
    return {"position": _b64(p.position, "f4"), "quaternion": _b64(p.quaternion, "f4")}


# ---- the static scene as meshcat commands ------------------------------------------------------------------
def _commands(scene: Scene, ghost: bool, cloud: Array | None) -> list[str]:
    import meshcat.geometry as g
    import umsgpack
    from meshcat.commands import SetObject, SetTransform
    from meshcat.path import Path as MPath

    cmds: list[dict[str, Any]] = []

    def put(path: tuple[str, ...], obj: Any, material: Any = None, matrix: Array | None = None) -> None:
        cmds.append(SetObject(obj, material, MPath(path)).lower())
        if matrix is not None:
            cmds.append(SetTransform(matrix, MPath(path)).lower())

    s = scene.scale
    bone_r, joint_r = 0.012 * s, 0.025 * s
    bone = g.MeshLambertMaterial(color=0xb8b8b8)
    joint = g.MeshLambertMaterial(color=0x555555)
    ghost_mat = g.MeshLambertMaterial(color=0x6ec6ff, transparent=True, opacity=0.3)

    def skeleton(root: str, bmat: Any, jmat: Any, frames: bool) -> None:
        for j in range(scene.n_joints):
            base = ("msk", root, f"j{j}")
            if j > 0:
                put(base + ("joint",), g.Sphere(joint_r), jmat)
            if frames:
                put(base + ("frame",), g.triad(0.12 * s))
            for k, end in enumerate(scene.bones[j]):
                length = float(np.linalg.norm(end))
                y = end / length
                helper = np.eye(3)[int(np.argmin(np.abs(y)))]
                x = np.cross(y, helper)
                x /= np.linalg.norm(x)
                m = np.eye(4)
                m[:3, :3] = np.column_stack([x, y, np.cross(x, y)])
                m[:3, 3] = 0.5 * end
                put(base + (f"bone{k}",), g.Cylinder(length, bone_r), bmat, m)

    skeleton("robot", bone, joint, True)
    if ghost:
        skeleton("ghost", ghost_mat, ghost_mat, False)
    for o in scene.obstacles:
        mat = g.MeshLambertMaterial(color=0x3a7bd5, transparent=True, opacity=0.3)
        geom = g.Sphere(o.radius) if o.kind == "sphere" else g.Cylinder(o.length, o.radius)
        put(("msk", "robot", f"j{o.joint}", "obstacles", o.muscle), geom, mat, o.placement)
    for r in scene.ranges:
        pts = r.segments.reshape(-1, 3).T.astype(np.float32)
        put(("msk", "robot", f"j{r.parent}", "ranges", r.joint),
            g.LineSegments(g.PointsGeometry(pts), g.LineBasicMaterial(color=0xff9900)))
    if cloud is not None:
        colors = ["#e6550d", "#31a354", "#756bb1", "#3182bd", "#de2d26", "#636363"]
        for e, (label, _, _) in enumerate(scene.link_ends):
            pts = cloud[:, e, :].T.astype(np.float32)
            c = colors[e % len(colors)]
            rgb = np.array([int(c[i:i + 2], 16) / 255.0 for i in (1, 3, 5)], np.float32)
            col = np.repeat(rgb[:, None], pts.shape[1], axis=1)
            put(("msk", "cloud", label), g.PointCloud(pts, col, size=0.012 * s))
    return [base64.b64encode(umsgpack.packb(c)).decode("ascii") for c in cmds]


# ---- frames of a replay ---------------------------------------------------------------------------------
def frame_rows(t: Array, fps: float | None, decimate: int | None) -> tuple[NDArray[np.int64], int]:
    """Rows of a log shown as replay frames, and the decimation used: every ``decimate``-th row, or the rows
    closest to ``fps`` frames per second of robot time (default :data:`DEFAULT_FPS`, then at most
    :data:`MAX_DEFAULT_FRAMES` frames).  The last row is always a frame."""
    n = len(t)
    if fps is not None and decimate is not None:
        raise InputError("give --fps or --decimate, not both")
    if decimate is not None:
        if decimate < 1:
            raise InputError(f"--decimate must be an integer >= 1, got {decimate}")
        k = int(decimate)
    else:
        rate = DEFAULT_FPS if fps is None else fps
        if not (np.isfinite(rate) and rate > 0):
            raise InputError(f"--fps must be a number of frames per second > 0, got {fps}")
        dt = float(np.median(np.diff(t))) if n > 1 else 1.0
        k = max(1, int(round(1.0 / (rate * dt)))) if dt > 0 else 1
        if fps is None and n / k > MAX_DEFAULT_FRAMES:
            k = int(np.ceil(n / MAX_DEFAULT_FRAMES))
    rows = np.arange(0, n, k)
    if rows[-1] != n - 1:
        rows = np.append(rows, n - 1)
    return rows.astype(np.int64), k


def _hold_finite(robot: Robot, alphas: Array) -> Array:
    """Configurations with a non-finite entry replaced by the previous finite one (the neutral pose at the
    start): a logged NaN must not stop the page from drawing the rest."""
    out = np.array(alphas, float)
    last = robot.skeleton.neutral()
    for k in range(len(out)):
        if np.all(np.isfinite(out[k])):
            last = out[k]
        else:
            out[k] = last
    return out


# ---- the page -------------------------------------------------------------------------------------------
@dataclass
class Page:
    """A page of ``msk view``: its HTML and what it shows (for the command's summary line)."""

    html: str
    kind: str
    frames: int
    decimate: int | None = None


def _camera(scene: Scene, poses: Poses) -> dict[str, list[float]]:
    pts = np.concatenate([poses.position.reshape(-1, 3), poses.paths.reshape(-1, 3)])
    lo, hi = np.percentile(pts, 1, axis=0), np.percentile(pts, 99, axis=0)
    target = 0.5 * (lo + hi)
    size = max(float(np.max(hi - lo)), scene.scale, 0.05)
    direction = np.array([1.0, -1.4, 0.8])
    direction /= np.linalg.norm(direction)
    return {"target": target.tolist(), "eye": (target + 1.0 * size * direction).tolist(),
            "floor": float(pts[:, 2].min() - 0.05 * size), "axes": 0.2 * scene.scale}


def _muscles(scene: Scene, colour: bool) -> list[dict[str, Any]]:
    return [{"name": n, "points": p, "color": _PALETTE[i % len(_PALETTE)] if colour else "#888888"}
            for i, (n, p) in enumerate(zip(scene.muscle_names, scene.muscle_points, strict=True))]


def _base(scene: Scene, poses: Poses, kind: str, title: str, info: list[str]) -> dict[str, Any]:
    paths, offset, step = _quantized(poses.paths)
    return {"kind": kind, "title": title, "info": info, "n_joints": scene.n_joints,
            "joint_names": scene.joint_names, "n_frames": int(poses.position.shape[0]),
            "n_points": int(sum(scene.muscle_points)), "paths": paths, "path_offset": offset, "path_step": step,
            "muscle_radius": 0.006 * scene.scale, "anchor_radius": 0.011 * scene.scale,
            "camera": _camera(scene, poses), **_poses_data(poses)}


def robot_page(robot: Robot, budget: int = POSE_BUDGET) -> Page:
    """The robot view: neutral pose, muscles, obstacles, ranges and one slider per degree of freedom."""
    scene = build_scene(robot)
    dofs, mode = slider_dofs(robot, budget)
    poses = compute_poses(scene, slider_poses(robot, dofs, mode))
    how = ("every combination of the slider values" if mode == "grid"
           else "each slider alone, the others at neutral (too many sliders for a grid)")
    info = [f"robot {robot.name}: {len(robot.skeleton.joints)} joints, {len(robot.muscles)} muscles "
            f"({robot.path})",
            f"sliders: {len(poses.position)} poses computed by msk, {how}"]
    info += [f"range {r.text}" for r in scene.ranges]
    data = _base(scene, poses, "robot", f"msk view: {robot.name}", info)
    data["muscles"] = _muscles(scene, True)
    data["dofs"] = [{"label": d.label, "values": list(d.values), "neutral": d.neutral} for d in dofs]
    data["mode"] = mode
    return Page(_render(scene, data, ghost=False, cloud=None), "robot", len(poses.position))


def session_page(session: Any, robot: Robot, fps: float | None = None, decimate: int | None = None,
                 cloud_points: int = CLOUD_POINTS) -> Page:
    """The session view: a replay of ``session`` (a :class:`msk.io.session.Session`) and the cloud of covered
    poses."""
    scene = build_scene(robot)
    t = np.asarray(session.t, float)
    rows, k = frame_rows(t, fps, decimate)
    alphas = _hold_finite(robot, session.alpha)
    poses = compute_poses(scene, alphas[rows])
    pick = np.unique(np.linspace(0, len(t) - 1, min(len(t), cloud_points)).astype(int))
    cloud = compute_poses(scene, alphas[pick], paths=False).ends
    info = [f"session {session.path.name}: robot {robot.name}, {len(t)} samples, {t[-1] - t[0]:.1f} s",
            f"replay: every {k}th sample ({len(rows)} frames); cloud: the end of each link at {len(pick)} samples"]
    data = _base(scene, poses, "session", f"msk view: {session.path.name}", info)
    data["muscles"] = _muscles(scene, True)
    data["times"] = _b64(t[rows], "f8")
    data["events"] = []
    data["cloud_legend"] = [label for label, _, _ in scene.link_ends]
    return Page(_render(scene, data, ghost=False, cloud=cloud), "session", len(rows), k)


def run_events(log: Any) -> list[dict[str, Any]]:
    """Marks of a run log's time bar: ``{"t", "kind", "label"}`` for each injection, the fault (detected,
    motors off), each start of a repetition after the first, and each stretch of QP fallbacks or overruns."""
    from msk.backend.faults import Injection

    frame = log.frame
    t = frame["t"].to_numpy(float)
    ev: list[dict[str, Any]] = []
    for spec in log.meta_json("msk.injections", []) or []:
        try:
            inj = Injection.parse(str(spec))
        except InputError:
            continue
        ev.append({"t": inj.t, "kind": "inject", "label": f"injected {spec}"})
    fault = log.meta_json("msk.fault", None)
    if isinstance(fault, dict):
        msg = fault.get("message") or fault.get("kind") or "fault"
        for key, what in (("t_detected", "fault detected"), ("t_motors_off", "motors off")):
            if isinstance(fault.get(key), int | float):
                ev.append({"t": float(fault[key]), "kind": "fault", "label": f"{what}: {msg}"})
    reason = log.metadata.get("msk.exit_reason")
    if reason and reason != "completed":
        ev.append({"t": float(t[-1]), "kind": "fault", "label": f"run ended: {reason}"})
    rep = frame["rep"].to_numpy(float)
    for i in np.flatnonzero(np.diff(rep) != 0) + 1:
        ev.append({"t": float(t[i]), "kind": "rep", "label": f"repetition {int(rep[i])} starts"})
    for col, what in (("qp_fallback", "QP fallback"), ("overrun", "overrun")):
        if col not in frame.columns:
            continue
        hits = np.flatnonzero(np.nan_to_num(frame[col].to_numpy(float)) > 0.5)
        if not hits.size:
            continue
        # one mark per cluster: flagged periods less than MERGE_GAP apart count as one stretch
        breaks = np.flatnonzero(np.diff(t[hits]) > MERGE_GAP) + 1
        for group in np.split(hits, breaks):
            span = f" to {t[group[-1]]:.2f} s" if len(group) > 1 else ""
            ev.append({"t": float(t[group[0]]), "kind": "warn",
                       "label": f"{what}: {len(group)} period(s){span}"})
    return sorted(ev, key=lambda e: e["t"])


def run_page(log: Any, robot: Robot, fps: float | None = None, decimate: int | None = None) -> Page:
    """The run view of ``log`` (a :class:`msk.io.runlog.RunLog`): replay at the measured pose, the ghost at
    the reference, muscles coloured by measured force, events on the time bar."""
    from msk.io.session import columns_to_alpha, q_columns

    frame = log.frame
    for pre in ("q", "q_ref"):
        missing = [c for c in q_columns(robot, pre) if c not in frame.columns]
        if missing:
            raise DataFileError(log.path, f"has no column {missing[0]} of robot {robot.name}: a log of another "
                                          "robot? give the robot it was recorded with (--robot)")
    logged = log.muscles
    if logged and logged != robot.muscle_names:
        raise DataFileError(log.path, f"its muscles {logged} are not those of robot {robot.name} "
                                      f"{robot.muscle_names}: give the robot it was recorded with (--robot)")
    scene = build_scene(robot)
    t = frame["t"].to_numpy(float)
    rows, k = frame_rows(t, fps, decimate)
    alpha = _hold_finite(robot, columns_to_alpha(robot, frame[q_columns(robot, "q")].to_numpy(float)))
    alpha_ref = _hold_finite(robot, columns_to_alpha(robot, frame[q_columns(robot, "q_ref")].to_numpy(float)))
    poses = compute_poses(scene, alpha[rows])
    ghost = compute_poses(scene, alpha_ref[rows], paths=False)
    fcols = [f"force.{m}" for m in robot.muscle_names]
    forces = (frame[fcols].to_numpy(float) if all(c in frame.columns for c in fcols)
              else np.full((len(t), len(fcols)), np.nan))[rows]
    finite = forces[np.isfinite(forces)]
    fmax = float(np.max(finite)) if finite.size else 1.0
    fmin = float(min(0.0, np.min(finite))) if finite.size else 0.0
    fmax = _nice_ceiling(max(fmax, fmin + 1e-3))
    events = run_events(log)
    info = [f"run {log.path.name}: robot {robot.name}, controller {log.controller or '?'}, "
            f"target {log.metadata.get('msk.target', '?')}, {len(t)} periods, {t[-1] - t[0]:.2f} s, exit "
            f"{log.metadata.get('msk.exit_reason') or 'not recorded'}",
            f"replay: every {k}th period ({len(rows)} frames); solid = measured pose, translucent = reference",
            f"{len(events)} marks on the time bar"]
    data = _base(scene, poses, "run", f"msk view: {log.path.name}", info)
    data["muscles"] = _muscles(scene, False)
    data["times"] = _b64(t[rows], "f8")
    data["ghost"] = _poses_data(ghost)
    data["forces"] = _b64(forces, "f4")
    data["force_range"] = [fmin, fmax]
    data["colormap"] = _viridis()
    data["events"] = events
    return Page(_render(scene, data, ghost=True, cloud=None), "run", len(rows), k)


def _nice_ceiling(x: float) -> float:
    """The smallest of 1, 2, 2.5, 5 times a power of ten that is >= x."""
    e = 10.0 ** np.floor(np.log10(x))
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        if m * e >= x * (1 - 1e-12):
            return float(m * e)
    return float(10 * e)  # pragma: no cover


def _viridis(n: int = 32) -> list[str]:
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    from matplotlib.colors import to_hex

    return [to_hex(cmap(i / (n - 1))) for i in range(n)]


def _json_script(data: dict[str, Any]) -> str:
    return json.dumps(data, separators=(",", ":")).replace("</", "<\\/")


def _render(scene: Scene, data: dict[str, Any], ghost: bool, cloud: Array | None) -> str:
    from msk import __version__

    js, notice = _viewer_js()
    data["commands"] = _commands(scene, ghost, cloud)
    data["msk_version"] = __version__
    page_js = (resources.files("msk.report") / "view.js").read_text(encoding="utf-8")
    text = (_TEMPLATE.replace("@TITLE@", html.escape(data["title"]))
            .replace("@NOTICE@", html.escape(notice).replace("--", "- -"))
            .replace("@CSS@", _CSS))
    head, tail = text.split("@SCRIPTS@")
    text = (head + f"<script>\n{js}\n</script>\n<script type=\"application/json\" id=\"msk-data\">"
            f"{_json_script(data)}</script>\n<script>\n{page_js}\n</script>" + tail)
    left = network_addresses(text)
    if left:
        raise InputError(f"the page would refer to network addresses {left} (a robot, muscle or file name "
                         "holding one?); rename it")
    return text


def write_page(path: str | Path, page: Page) -> Path:
    """Write ``page`` to ``path`` (a missing parent directory is made); DataFileError if it cannot."""
    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(page.html, encoding="utf-8")
    except OSError as e:
        raise DataFileError(p, f"cannot write: {e.strerror or e}") from e
    return p


_CSS = """
html, body { margin: 0; height: 100%; overflow: hidden; font: 13px/1.35 system-ui, sans-serif; }
#meshcat-pane { width: 100vw; height: 100vh; overflow: hidden; }
#msk-info { position: absolute; left: 8px; top: 8px; max-width: 46vw; background: rgba(255,255,255,.85);
  padding: 6px 9px; border-radius: 4px; }
#msk-info h1 { font-size: 14px; margin: 0 0 3px 0; }
#msk-info p { margin: 1px 0; color: #333; }
#msk-sliders { position: absolute; left: 8px; bottom: 8px; background: rgba(255,255,255,.85); padding: 6px 9px;
  border-radius: 4px; max-height: 55vh; overflow-y: auto; }
#msk-sliders label { display: grid; grid-template-columns: 11em 14em 5em; align-items: center; gap: 6px; }
#msk-bar { position: absolute; left: 8px; right: 8px; bottom: 8px; display: flex; gap: 8px; align-items: center;
  background: rgba(255,255,255,.88); padding: 5px 8px; border-radius: 4px; }
#msk-bar button { width: 4.5em; }
#msk-timeline { position: relative; flex: 1; height: 30px; }
#msk-time { position: absolute; left: 0; right: 0; top: 12px; width: 100%; margin: 0; }
#msk-events { position: absolute; left: 0; right: 0; top: 0; height: 10px; }
#msk-events div { position: absolute; top: 0; width: 3px; height: 10px; margin-left: -1px; cursor: pointer; }
#msk-tlabel { min-width: 8.5em; text-align: right; font-variant-numeric: tabular-nums; }
#msk-colorbar { position: absolute; right: 8px; bottom: 56px; width: 220px; background: rgba(255,255,255,.88);
  padding: 5px 8px; border-radius: 4px; }
#msk-colorbar .ramp { height: 12px; }
#msk-colorbar .ticks { display: flex; justify-content: space-between; }
#msk-legend span { display: inline-block; margin-right: 8px; }
#msk-legend i { display: inline-block; width: 10px; height: 10px; margin-right: 3px; vertical-align: -1px; }
"""

_TEMPLATE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>@TITLE@</title>
<!-- @NOTICE@ -->
<style>@CSS@</style></head>
<body>
<div id="meshcat-pane"></div>
<div id="msk-info"></div>
@SCRIPTS@
</body></html>
"""
