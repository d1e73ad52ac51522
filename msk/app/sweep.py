"""``msk sweep``: robustness sweeps on Dask.  Each (draw, controller, gain point) is one ``msk run``
(:func:`msk.app.run.execute_run`), scheduled on a Dask distributed cluster: by default a LocalCluster of W
worker processes bound to 127.0.0.1, or an existing scheduler (``--address``).

* A draw is a seed: the run's simulator noise and, with ``--plant``, its plant deviations are drawn from
  :func:`draw_seed` (sweep seed, draw), so every controller and gain point of a draw meets the same plant,
  and the table is the same for any number of workers and any order of completion.
* A gain point is one combination of the ``--set KEY=V1,V2,...`` values (their Cartesian product).
* A worker pays the imports, the numba caches and the robot's gain design once (:class:`SweepWarmup`, the
  module-level :data:`_ASSETS`), not once per run.
* A run that faults is a row with its fault kind; an exception in a task is a row with exit_reason ``error``
  and the message.  Rows are journalled (fsynced) as they finish (:class:`msk.io.sweep.SweepWriter`); the
  file appears, whole and sorted, when the sweep ends (Ctrl-C and SIGTERM too); a SIGKILL leaves the
  journal, whose rows ``resume`` keeps, with those of an earlier file, and skips.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import logging
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from msk.app.run import RunConfig
from msk.core.errors import DataFileError, InputError
from msk.io.sweep import FIGURES, SweepWriter, sweep_columns

#: The run options a sweep passes through to every run (and records, so that --resume can check them).
RUN_OPTIONS = ("robot", "target", "jacobian", "gains", "control", "trajectory", "friction", "force_sensor",
               "muscle_model", "repeat", "overrides", "observer", "max_error")


@dataclass
class SweepConfig:
    """Everything ``msk sweep`` needs (see ``msk sweep --help``).  ``run`` holds the options of every run
    (its ``controller``, ``seed``, ``output`` are set per run)."""

    run: RunConfig
    controllers: list[str]
    draws: int
    output: str
    sets: list[str] = field(default_factory=list)
    plant: str | None = None
    seed: int = 0
    workers: int = 1
    address: str | None = None
    resume: bool = False
    logs: str | None = None
    overwrite: bool = False


@dataclass(frozen=True)
class Task:
    """One run of the sweep."""

    draw: int
    controller: str
    gain: int
    point: tuple[tuple[str, str], ...]    # the gain point: (--set key, value) pairs
    run_seed: int

    @property
    def key(self) -> tuple[int, str, int]:
        return (self.draw, self.controller, self.gain)


# ------------------------------------------------------------------------------------------------ the plan

def draw_seed(seed: int, draw: int) -> int:
    """The seed of draw ``draw`` of a sweep seeded ``seed``: numpy's SeedSequence([seed, draw]), 31 bits."""
    return int(np.random.SeedSequence([int(seed), int(draw)]).generate_state(1, dtype=np.uint32)[0] >> 1)


def parse_sets(sets: list[str]) -> list[tuple[str, list[str]]]:
    """``--set KEY=V1,V2,...`` -> [(KEY, [V1, V2, ...])], keys checked against control.toml's override keys."""
    from msk.io.control_toml import resolve_override_key

    out: list[tuple[str, list[str]]] = []
    for s in sets:
        key, eq, vals = s.partition("=")
        key = key.strip()
        values = _split_values(vals)
        if not eq or not key or not any(values) or any(v == "" for v in values):
            raise InputError(f"--set {s!r}: expected SECTION.KEY=V1,V2,... (e.g. --set dsc.mu1=0.01,0.02)")
        resolve_override_key(key)  # an unknown key: InputError naming it
        if key in [k for k, _ in out]:
            raise InputError(f"--set {key}: given twice; list all its values in one --set {key}=V1,V2,...")
        out.append((key, values))
    return out


def _split_values(text: str) -> list[str]:
    """``"1,2,[3,4]"`` -> ``["1", "2", "[3,4]"]``: commas inside brackets belong to a list value."""
    out, depth, cur = [], 0, ""
    for ch in text:
        if ch == "," and depth == 0:
            out.append(cur.strip())
            cur = ""
            continue
        depth += {"[": 1, "]": -1}.get(ch, 0)
        cur += ch
    out.append(cur.strip())
    return out


def gain_points(sets: list[tuple[str, list[str]]]) -> list[tuple[tuple[str, str], ...]]:
    """The Cartesian product of the --set values, first key slowest; one empty point without --set."""
    keys = [k for k, _ in sets]
    return [tuple(zip(keys, combo, strict=True)) for combo in itertools.product(*[v for _, v in sets])]


def _is_number(v: str) -> bool:
    try:
        float(v)
    except ValueError:
        return False
    return True


def set_columns(sets: list[tuple[str, list[str]]]) -> list[tuple[str, str]]:
    return [(f"set.{k}", "float64" if all(_is_number(v) for v in vals) else "string") for k, vals in sets]


def _plant_supported() -> bool:
    return "plant" in {f.name for f in dataclasses.fields(RunConfig)}


def flatten_drawn(drawn: dict[str, Any] | None) -> dict[str, float]:
    """The drawn plant deviations of a run (``RunResult.extra["plant"]``) as sweep columns
    ``p.SECTION.KEY[.ITEM][.AXIS]``: ``links`` -> skeleton, ``muscles`` -> muscles, ``joints`` -> sensors."""
    out: dict[str, float] = {}
    if not drawn:
        return out
    sections = {"links": "skeleton", "muscles": "muscles", "joints": "sensors"}
    scalars = {"joint_friction_scale": "friction.joint_scale", "force_noise_scale": "sensors.force_noise_scale"}

    def put(name: str, x: Any) -> None:
        if isinstance(x, list | tuple):
            axes = "xyz" if len(x) <= 3 else [str(i) for i in range(len(x))]
            for a, xi in zip(axes, x, strict=False):
                out[f"{name}.{a}"] = float(xi)
        elif isinstance(x, int | float) and not isinstance(x, bool):
            out[name] = float(x)

    for k, v in drawn.items():
        if k in ("file", "seed"):
            continue
        if isinstance(v, dict):
            sec = sections.get(k, k)
            for item, entries in v.items():
                if isinstance(entries, dict):
                    for key, x in entries.items():
                        put(f"p.{sec}.{key}.{item}", x)
                else:
                    put(f"p.{sec}.{item}", entries)
        else:
            put(f"p.{scalars.get(k, k)}", v)
    return out


@dataclass
class SweepPlan:
    """The checked sweep: its runs, the file's columns and metadata."""

    tasks: list[Task]
    columns: list[tuple[str, str]]
    metadata: dict[str, Any]
    repetitions: int
    plant_file: str | None


def plan_sweep(cfg: SweepConfig) -> SweepPlan:
    """Check every input (before a cluster is started) and list the runs."""
    from msk.control.controller import controller_class
    from msk.control.trajectory import default_trajectory, load_trajectory
    from msk.io.control_toml import load_control_params, parse_overrides
    from msk.model.robot import load_robot

    if cfg.draws < 1:
        raise InputError(f"--draws must be at least 1, got {cfg.draws}")
    if cfg.address is None and cfg.workers < 1:
        raise InputError(f"--workers must be at least 1, got {cfg.workers}")
    if cfg.address is not None and not cfg.address.startswith("tcp://"):
        raise InputError(f"--address {cfg.address}: expected tcp://HOST:PORT of a Dask scheduler")
    if not cfg.controllers:
        raise InputError("--controller: give at least one controller")
    if len(set(cfg.controllers)) != len(cfg.controllers):
        raise InputError("--controller: a controller is given twice")
    for c in cfg.controllers:
        controller_class(c)
    if cfg.run.target != "sim":
        raise InputError("msk sweep runs on the simulator (--target sim): a robot on a bus is one plant, not a "
                         "distribution of them")
    out = Path(cfg.output)
    if out.is_dir():
        raise InputError(f"-o {out}: is a directory")
    if not out.parent.exists():
        raise InputError(f"-o {out}: directory {out.parent} does not exist")
    if cfg.logs is not None and not Path(cfg.logs).is_dir():
        raise InputError(f"--logs {cfg.logs}: not a directory")
    sets = parse_sets(cfg.sets)
    robot = load_robot(cfg.run.robot)
    from msk.io.outputs import check_outputs, robot_inputs

    inputs = [*robot_inputs(robot), ("--trajectory", cfg.run.trajectory), ("--control", cfg.run.control),
              ("--gains", cfg.run.gains), ("--plant", cfg.plant), ("--logs", cfg.logs)]
    # an existing table is kept by --resume (its rows are the sweep's first) or replaced with --overwrite;
    # so is the journal of a killed sweep (OUTPUT.partial): --resume reads it, nothing else replaces it
    if not cfg.resume:
        from msk.io.parquet import journal_path, journal_rows

        j = journal_path(out)
        n = journal_rows(j) if j.exists() else 0
        if n:
            raise InputError(f"-o {out}: {j} holds {n} rows of an interrupted sweep; give --resume to keep them "
                             f"and run the rest, or `msk recover {out}` to make them a file (or delete {j})")
    check_outputs([("-o", out)], inputs, overwrite=cfg.overwrite or cfg.resume,
                  recordings=() if cfg.resume else ("-o",))
    params = load_control_params(robot, cfg.run.control)
    base = list(cfg.run.overrides)
    points = gain_points(sets)
    for pt in points:  # every gain point must be a valid override set
        params.with_overrides(**parse_overrides(base + [f"{k}={v}" for k, v in pt]))
    traj = (load_trajectory(cfg.run.trajectory, robot, params) if cfg.run.trajectory
            else default_trajectory(robot, params))
    reps = int(cfg.run.repeat) if cfg.run.repeat is not None else int(traj.repetitions)
    if reps < 1:
        raise InputError(f"--repeat must be at least 1, got {reps}")
    plant_cols: list[str] = []
    plant_file = None
    if cfg.plant is not None:
        if not _plant_supported():
            raise InputError("--plant: this msk run has no plant-deviation files (msk run --plant)")
        from msk.io.plant_toml import resolve_plant_path
        from msk.sim.deviation import plant_from_spec

        plant_file = str(resolve_plant_path(cfg.plant, robot.directory))
        _, _, drawn = plant_from_spec(robot, _seeded_plant(plant_file, draw_seed(cfg.seed, 0)))
        plant_cols = list(flatten_drawn(drawn))
    tasks = [Task(d, c, g, pt, draw_seed(cfg.seed, d))
             for d in range(cfg.draws) for c in cfg.controllers for g, pt in enumerate(points)]
    run_opts = {k: getattr(cfg.run, k) for k in RUN_OPTIONS}
    meta = {"msk.robot": robot.name, "msk.controllers": list(cfg.controllers), "msk.draws": cfg.draws,
            "msk.seed": cfg.seed, "msk.sets": [[k, v] for k, v in sets],
            "msk.plant": _file_text(plant_file) if plant_file else None,
            "msk.plant_file": plant_file or "", "msk.run": run_opts, "msk.repetitions": reps,
            "msk.created": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    return SweepPlan(tasks, sweep_columns(set_columns(sets), plant_cols, reps), meta, reps, plant_file)


def _file_text(path: str) -> str:
    return Path(path).read_text(encoding="utf-8")


def _seeded_plant(path: str, seed: int, directory: Path | None = None) -> str:
    """A copy of plant-deviation file ``path`` whose ``seed`` is ``seed`` (the draw's), in ``directory``
    (default: a fresh temporary directory); returns its path."""
    import tomllib

    import tomli_w

    try:
        doc = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise DataFileError(Path(path), f"cannot read the plant-deviation file: {e}") from e
    doc["seed"] = int(seed)
    d = Path(directory) if directory is not None else Path(tempfile.mkdtemp(prefix="msk-sweep-plant-"))
    out = d / f"{Path(path).stem}-seed{seed}.toml"
    out.write_text(tomli_w.dumps(doc), encoding="utf-8")
    return str(out)


# ------------------------------------------------------------------------------------- the worker side

#: Per worker process: what a run would otherwise rebuild every time, keyed by (robot, gains, control).
_ASSETS: dict[tuple[Any, ...], dict[str, Any]] = {}


def worker_assets(run: RunConfig) -> dict[str, Any]:
    """This process's assets for the runs of ``run``: a scratch directory and, when the robot ships no
    gains.toml and none is given, its default gain design written once to a gains.toml there (the design
    is 0.65 s of a 2.5 s sphere5 run).  Built at the first call, then reused."""
    key = (run.robot, run.gains, run.control)
    got = _ASSETS.get(key)
    if got is not None:
        return got
    from msk.app.run import resolve_gains
    from msk.control.gains import write_gains
    from msk.model.robot import load_robot

    robot = load_robot(run.robot)
    scratch = Path(tempfile.mkdtemp(prefix="msk-sweep-"))
    gains_path = run.gains
    if gains_path is None:
        gains, source = resolve_gains(robot, None)
        if source == "control.toml defaults":
            gains_path = str(write_gains(scratch / "gains.toml", gains, robot))
        else:
            gains_path = source
    got = {"scratch": scratch, "gains": gains_path, "robot": robot}
    _ASSETS[key] = got
    return got


def _warm(run: RunConfig) -> None:
    """Import the run's modules and build the worker's assets (numba caches load at the first import)."""
    import msk.app.run  # noqa: F401
    import msk.sim.backend  # noqa: F401

    worker_assets(run)


try:
    from distributed.diagnostics.plugin import WorkerPlugin as _WorkerPlugin
except ImportError:  # pragma: no cover - dask[distributed] is a dependency
    _WorkerPlugin = object  # type: ignore[assignment,misc]


class SweepWarmup(_WorkerPlugin):  # type: ignore[misc,valid-type]
    """A Dask worker plugin: at a worker's start, the imports and :func:`worker_assets` of the sweep.

    ``own_session`` (the local cluster's workers): the worker process leaves the terminal's session
    (``setsid``), so that Ctrl-C reaches the sweep's driver only, which then shuts the cluster down in order;
    and where Linux groups the CPU share by session (``sched_autogroup``), each worker gets its own share,
    as separate ``msk run`` processes would, instead of all workers splitting the share of one terminal.
    """

    name = "msk-sweep-warmup"

    def __init__(self, run: RunConfig, own_session: bool = False) -> None:
        self.run = run
        self.own_session = own_session

    def setup(self, worker: Any) -> None:
        if self.own_session and hasattr(os, "setsid"):
            try:
                os.setsid()
            except OSError:  # already a session or process-group leader
                pass
        _warm(self.run)


def _figures(metrics: list[dict[str, Any]], reps: int) -> dict[str, Any]:
    row: dict[str, Any] = {"reps": len(metrics)}
    for m in metrics:
        i = int(m.get("rep", 0))
        if i < reps:
            for f in FIGURES:
                row[f"rep{i}.{f}"] = m.get(f)
    for f in FIGURES:
        vals = np.array([m.get(f) for m in metrics if m.get(f) is not None], dtype=float)
        vals = vals[np.isfinite(vals)]
        row[f] = float(vals.mean()) if len(vals) else None
    return row


class _WarningCount(logging.Handler):
    """Counts the warnings msk logs during one run (a sweep keeps them out of the terminal)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.count = 0

    def emit(self, record: logging.LogRecord) -> None:
        self.count += 1


def run_task(task: Task, run: RunConfig, plant_file: str | None, reps: int, logs: str | None) -> dict[str, Any]:
    """One run of the sweep, on a worker: a row of the sweep table.  Never raises: an exception is a row with
    exit_reason ``error``, its class as ``fault_kind`` and its message.  The warnings msk logs during the
    run are counted (``warnings``), not printed."""
    counter = _WarningCount()
    logger = logging.getLogger("msk")
    propagate = logger.propagate
    logger.addHandler(counter)
    logger.propagate = False
    try:
        row = _run_task(task, run, plant_file, reps, logs)
    finally:
        logger.removeHandler(counter)
        logger.propagate = propagate
    row["warnings"] = counter.count
    return row


def _run_task(task: Task, run: RunConfig, plant_file: str | None, reps: int, logs: str | None) -> dict[str, Any]:
    from msk.app.run import execute_run

    row: dict[str, Any] = {"draw": task.draw, "controller": task.controller, "gain": task.gain,
                           "run_seed": task.run_seed}
    for k, v in task.point:
        row[f"set.{k}"] = float(v) if _is_number(v) else v
    wall0 = time.perf_counter()
    log = None
    try:
        assets = worker_assets(run)
        name = f"draw{task.draw:04d}-{task.controller}-g{task.gain}.parquet"
        log = Path(logs) / name if logs else Path(assets["scratch"]) / name
        cfg = dataclasses.replace(run, controller=task.controller, seed=task.run_seed, output=str(log),
                                  gains=assets["gains"], overrides=list(run.overrides)
                                  + [f"{k}={v}" for k, v in task.point])
        if plant_file is not None:
            from msk.sim.deviation import plant_from_spec

            seeded = _seeded_plant(plant_file, task.run_seed, assets["scratch"])
            row.update(flatten_drawn(plant_from_spec(assets["robot"], seeded)[2]))
            cfg = dataclasses.replace(cfg, plant=seeded)  # type: ignore[call-arg]
        result = execute_run(cfg)
        fault = result.fault or {}
        row.update({"exit_reason": result.exit_reason, "fault_kind": str(fault.get("kind") or ""),
                    "message": str(fault.get("message") or ""), "duration": float(result.duration)})
        row.update(_figures(result.metrics, reps))
    except Exception as e:  # every failure is a row, never a crash of the sweep
        row.update({"exit_reason": "error", "fault_kind": e.__class__.__name__,
                    "message": str(getattr(e, "message", None) or e), "reps": 0})
    finally:
        if log is not None and not logs:
            for p in (log, log.with_suffix(".blf")):
                p.unlink(missing_ok=True)
    row["wall_time"] = time.perf_counter() - wall0
    return row


# ------------------------------------------------------------------------------------- the driver side

@dataclass
class SweepResult:
    """What a sweep did: the engine, the rows written this time and before (resume), wall time."""

    output: str
    workers: int
    draws: int
    controllers: list[str]
    rows: int
    skipped: int
    failed: int
    wall_time: float
    interrupted: bool = False
    summary: list[dict[str, Any]] = field(default_factory=list)
    scheduler: str = ""

    def to_dict(self) -> dict[str, Any]:
        """The ``msk sweep --json`` document (docs/contracts.md)."""
        return {"engine": "dask", "workers": self.workers, "draws": self.draws,
                "controllers": [{"controller": e["controller"], "runs": e["runs"], "failed": e["failed"],
                                 "dq_mean": e["dq_mean"]} for e in self.summary],
                "output": self.output, "wall_time": self.wall_time, "rows": self.rows, "resumed": self.skipped,
                "interrupted": self.interrupted}


def start_cluster(workers: int) -> tuple[Any, Any]:
    """A LocalCluster of ``workers`` processes, one thread each, quiet, no dashboard, every server on
    127.0.0.1; returns (cluster, client)."""
    import warnings

    import dask
    from distributed import Client, LocalCluster
    from distributed.utils import get_mp_context

    # the scheduler's HTTP server (health, metrics; no dashboard) listens on the scheduler's host, 127.0.0.1,
    # at 8787 or, when another cluster holds that port, a free one: the warning about it is not ours to show.
    # The workers fork from one forkserver that imported the run's modules once (msk.app.sweep_preload),
    # instead of each spawned worker importing them again.
    with warnings.catch_warnings(), dask.config.set({"distributed.worker.multiprocessing-method": "forkserver"}):
        warnings.simplefilter("ignore", UserWarning)
        get_mp_context().set_forkserver_preload(["distributed", "msk.app.sweep_preload"])
        cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True, host="127.0.0.1",
                               protocol="tcp://", dashboard_address=None, worker_dashboard_address=None,
                               silence_logs=logging.ERROR)
    try:
        client = Client(cluster)
    except BaseException:
        cluster.close()
        raise
    return cluster, client


def listen_addresses(client: Any) -> list[str]:
    """Every address the cluster's servers listen on: the scheduler's, each worker's and each nanny's."""
    info = client.scheduler_info()
    addrs = [client.scheduler.address]
    for addr, w in info.get("workers", {}).items():
        addrs.append(addr)
        if w.get("nanny"):
            addrs.append(w["nanny"])
    return addrs


def _read_done(path: Path, meta: dict[str, Any]) -> list[dict[str, Any]]:
    """--resume: the rows of an earlier sweep into ``path``: those of the file ``path`` and those of its
    journal ``path.partial`` (left by a killed sweep), each checked to be the same sweep.  A row of the
    journal whose run is in the file already is the same run (tasks are seeded), kept once.  Neither file
    is changed."""
    from msk.io.parquet import is_records_journal, journal_path, journal_rows, read_records_journal
    from msk.io.sweep import SCHEMA, read_sweep

    sources: list[tuple[Path, dict[str, Any], list[dict[str, Any]]]] = []
    if path.is_file():
        old = read_sweep(path)
        sources.append((path, old.metadata, old.frame.to_dict("records")))
    j = journal_path(path)
    if j.is_file() and not is_records_journal(j) and journal_rows(j):
        raise DataFileError(j, "holds an interrupted recording that is not a sweep's (a run or session journal): "
                               f"`msk recover {path}` it, or give another -o")
    if j.is_file():
        try:
            jr = read_records_journal(j)
        except DataFileError as e:
            if "holds no intact header" not in e.problem:
                raise
            jr = None  # killed before the header was complete: nothing recorded
        if jr is not None:
            if jr.metadata.get("msk.schema") != SCHEMA:
                raise DataFileError(j, f"the journal of a {jr.metadata.get('msk.schema')!r} file, not of a sweep")
            sources.append((j, {k: _decode(v) for k, v in jr.metadata.items()}, jr.row_list))
    rows: list[dict[str, Any]] = []
    seen: set[tuple[int, str, int]] = set()
    for src, md, src_rows in sources:
        for k in ("msk.robot", "msk.seed", "msk.sets", "msk.plant", "msk.run", "msk.repetitions"):
            mine = json.loads(json.dumps(meta.get(k)))
            if md.get(k) != mine:
                raise InputError(f"--resume: {src} was written by a sweep with other options "
                                 f"({k.removeprefix('msk.')}: {md.get(k)!r}, now {mine!r}); give another -o or "
                                 "drop --resume")
        for r in src_rows:
            if r.get("exit_reason") == "interrupted":
                continue
            key = (int(r["draw"]), str(r["controller"]), int(r["gain"]))
            if key not in seen:
                seen.add(key)
                rows.append({k: (None if _isnan(v) else v) for k, v in r.items()})
    return rows


def _decode(v: str) -> Any:
    try:
        return json.loads(v)
    except json.JSONDecodeError:
        return v


def _isnan(v: Any) -> bool:
    return isinstance(v, float) and v != v


def run_sweep(cfg: SweepConfig, on_row: Callable[[dict[str, Any], int, int], None] | None = None,
              on_start: Callable[[int, int], None] | None = None,
              on_cluster: Callable[[Any], None] | None = None) -> SweepResult:
    """Run the sweep of ``cfg`` (the library side of ``msk sweep``).

    ``on_start(total, done)`` is called once the runs are listed, ``on_cluster(client)`` once the Dask
    client is connected (before the runs are submitted), ``on_row(row, done, total)`` at every finished run.
    Ctrl-C (KeyboardInterrupt) keeps the rows written so far: the file is closed, the cluster shut down, and
    the result says ``interrupted``.
    """
    plan = plan_sweep(cfg)
    out = Path(cfg.output)
    done_rows: list[dict[str, Any]] = []
    if cfg.resume:
        done_rows = _read_done(out, plan.metadata)
    names = {n for n, _ in plan.columns}
    done_rows = [{k: v for k, v in r.items() if k in names} for r in done_rows]
    done_keys = {(int(r["draw"]), str(r["controller"]), int(r["gain"])) for r in done_rows}
    todo = [t for t in plan.tasks if t.key not in done_keys]
    wall0 = time.perf_counter()
    # the journal starts with the rows kept (it replaces a killed sweep's journal atomically); the old
    # file is untouched until close() moves the new, whole table over it
    writer = SweepWriter(out, plan.columns, plan.metadata, rows=done_rows, replace_journal=cfg.resume)
    # SIGTERM (a service manager's stop, `kill PID`) ends the sweep as Ctrl-C does: the file keeps its rows
    import signal
    import threading

    def _term(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    old_term = signal.signal(signal.SIGTERM, _term) if threading.current_thread() is threading.main_thread() \
        else None
    all_rows: list[dict[str, Any]] = list(done_rows)
    interrupted = False
    workers = cfg.workers
    scheduler = ""
    cluster = client = None
    try:
        total = len(plan.tasks)
        if on_start is not None:
            on_start(total, len(all_rows))
        if todo:
            from distributed import Client, as_completed

            if cfg.address is None:
                cluster, client = start_cluster(cfg.workers)
            else:
                client = Client(cfg.address, timeout=10)
                workers = len(client.scheduler_info().get("workers", {}))
            scheduler = str(client.scheduler.address)
            if on_cluster is not None:
                on_cluster(client)
            client.register_plugin(SweepWarmup(cfg.run, own_session=cluster is not None))
            futures = {client.submit(run_task, t, cfg.run, plan.plant_file, plan.repetitions, cfg.logs,
                                     key=f"msk-sweep-{t.draw}-{t.controller}-{t.gain}-{t.run_seed}", pure=False): t
                       for t in todo}
            for fut in as_completed(list(futures)):
                t = futures[fut]
                try:
                    row = fut.result()
                except Exception as e:  # a worker that died, a task that could not be sent
                    row = {"draw": t.draw, "controller": t.controller, "gain": t.gain, "run_seed": t.run_seed,
                           **{f"set.{k}": (float(v) if _is_number(v) else v) for k, v in t.point},
                           "exit_reason": "error", "fault_kind": e.__class__.__name__, "message": str(e),
                           "reps": 0}
                if row.get("exit_reason") == "interrupted":  # a worker's run cut by Ctrl-C: not a result
                    continue
                writer.append(row)
                all_rows.append(row)
                if on_row is not None:
                    on_row(row, len(all_rows), total)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        wall = time.perf_counter() - wall0
        writer.update_metadata({"msk.engine": "dask", "msk.workers": workers, "msk.wall_time": wall,
                                "msk.complete": not interrupted and len(all_rows) == len(plan.tasks)})
        writer.close()
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
        for closer in (client, cluster):
            if closer is not None:
                try:
                    closer.close()
                except Exception:  # noqa: S110 - shutting down anyway
                    pass
    from msk.io.sweep import read_sweep
    from msk.report.sweep import robustness

    table = read_sweep(out)
    summary = robustness(table)
    failed = int((table.frame["exit_reason"] != "completed").sum())
    return SweepResult(str(out), workers, cfg.draws, list(cfg.controllers), len(all_rows), len(done_rows),
                       failed, wall, interrupted, summary, scheduler)


__all__ = ["SweepConfig", "SweepResult", "SweepWarmup", "Task", "draw_seed", "flatten_drawn", "gain_points",
           "listen_addresses", "parse_sets", "plan_sweep", "run_sweep", "run_task", "start_cluster"]
