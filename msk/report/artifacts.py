"""The inputs of ``msk report``: run logs, fitted-model directories, gains files and tune-force JSON documents.

Each positional argument is classified by its content, not its name (:func:`classify`):

* a Parquet file of schema ``run/1``                      -> a run (:func:`msk.io.runlog.read_run_log`);
* a Parquet file of schema ``sweep/1`` (``msk sweep``)     -> a sweep (:func:`msk.io.sweep.read_sweep`);
* a Parquet session (``session/1``) or another schema      -> refused (:class:`DataFileError`, exit 2);
* a directory with ``metadata.json`` of schema ``muscle-model/1`` (``msk fit-jacobian -o DIR``), or that
  ``metadata.json`` itself                                 -> a fitted muscle model (Table 4.2 and its plots);
* a JSON document ``{"period": T, "muscles": [{"name", "step": {...}, "pd": {...}}, ...]}``
  (``msk tune-force --json``)                              -> a force-controller design (its step figures);
* a TOML gains file of schema ``gains/1`` (``msk tune-force -o gains.toml``) -> a force-controller design
  whose step responses are simulated on the robot's non-linear muscles (:func:`gain_steps`);
* anything else (a text file, an empty file, a missing path) -> refused, naming the file and what it is.

:func:`build_report` loads them all and computes every run's figures (:mod:`msk.report.metrics`);
:meth:`Report.to_json` is the document ``msk report --json`` prints.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from msk.core.errors import DataFileError
from msk.io.runlog import RunLog, read_run_log
from msk.report.metrics import infer_joints, rank_key, summarize_run

MODEL_SCHEMA = "muscle-model/1"
#: The step-response figures of ``msk tune-force`` (rise time 10-90 % [s], overshoot [fraction], settling
#: time 2 % [s], steady-state error [N], peak voltage [V]).
STEP_FIGURES = ("rise_time", "overshoot", "settling_time", "steady_state_error", "peak_voltage")
#: Per-muscle columns of a fitted model's metrics (docs/contracts.md, ``msk fit-jacobian --json``).
MODEL_FIGURES = ("model", "n_train", "n_val", "rmse", "mae", "r2")

RUN, MODEL, TUNE_FORCE, GAINS, SWEEP = "run", "model", "tune-force", "gains", "sweep"
GAINS_SCHEMA = "gains/1"


# -------------------------------------------------------------------------------------- classification

def classify(path: str | Path) -> str:
    """What an argument of ``msk report`` is: :data:`RUN`, :data:`SWEEP`, :data:`MODEL`, :data:`TUNE_FORCE` or
    :data:`GAINS`.

    Raises :class:`DataFileError` naming the file and what it is when it is none of these (a session file
    and a Parquet file of an unknown schema are refused when the run log is read, with their schema).
    """
    p = Path(path)
    if p.is_dir():
        if (p / "metadata.json").is_file():
            return MODEL
        raise DataFileError(p, "a directory without metadata.json: not a fitted-model directory "
                               "(msk fit-jacobian -o DIR writes one) nor a run log")
    if not p.exists():
        raise DataFileError(p, "file not found")
    if not p.is_file():
        raise DataFileError(p, "not a regular file")
    try:
        with p.open("rb") as fh:
            head = fh.read(4096)
    except OSError as e:
        raise DataFileError(p, f"cannot read: {e.strerror or e}") from e
    if not head:
        raise DataFileError(p, "an empty file, not a run log")
    if head.startswith(b"PAR1"):
        from msk.io.sweep import is_sweep_file

        return SWEEP if is_sweep_file(p) else RUN
    doc = _try_json(p, head)
    if isinstance(doc, dict):
        schema = str(doc.get("schema", ""))
        if schema.startswith("muscle-model/"):
            return MODEL
        if _looks_like_tune_force(doc):
            return TUNE_FORCE
        raise DataFileError(p, "a JSON document that is neither a tune-force result ({\"period\", "
                               "\"muscles\": [{\"name\", \"step\", ...}]}) nor a fitted model's "
                               "metadata.json")
    if doc is not None:
        raise DataFileError(p, f"a JSON {type(doc).__name__}, not a run log, model or tune-force document")
    toml_doc = _try_toml(p, head)
    if isinstance(toml_doc, dict):
        if toml_doc.get("schema") == GAINS_SCHEMA:
            return GAINS
        raise DataFileError(p, f"a TOML file of schema {toml_doc.get('schema')!r}, not a gains file "
                               f"({GAINS_SCHEMA!r}, written by msk tune-force -o gains.toml)")
    what = "a text file" if _is_text(head) else "a binary file that is not Parquet"
    raise DataFileError(p, f"{what}, not a run log (a run/1 Parquet file written by msk run), a fitted-model "
                           "directory, a gains file (msk tune-force -o gains.toml) or a tune-force JSON")


def _is_text(head: bytes) -> bool:
    if b"\0" in head:
        return False
    try:
        head.decode("utf-8")
    except UnicodeDecodeError as e:
        return e.start > len(head) - 4  # a multi-byte character cut at the end of the sample
    return True


def _try_json(p: Path, head: bytes) -> Any:
    if not _is_text(head) or head.lstrip()[:1] not in (b"{", b"["):
        return None
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        return None


def _try_toml(p: Path, head: bytes) -> Any:
    if not _is_text(head):
        return None
    import tomllib

    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError):
        return None


def _looks_like_tune_force(doc: dict[str, Any]) -> bool:
    muscles = doc.get("muscles")
    return isinstance(muscles, list) and ("period" in doc or any(
        isinstance(m, dict) and ("step" in m or "pd" in m) for m in muscles))


# ---------------------------------------------------------------------------------------------- models

@dataclass
class ModelArtifact:
    """A fitted muscle model directory as the report shows it: per-muscle metrics (Table 4.2) and plots."""

    path: Path
    robot: str
    schema: str
    metrics: list[dict[str, Any]]
    plots: list[Path]
    settings: dict[str, Any] = field(default_factory=dict)   # scalar metadata entries (fit settings, ...)
    summary: str | None = None                               # the human-readable summary, if written
    notes: list[str] = field(default_factory=list)           # what was missing or odd
    meta: dict[str, Any] = field(default_factory=dict)       # metadata.json as read (sessions, warnings, ...)

    def to_json(self) -> dict[str, Any]:
        return {"path": str(self.path), "robot": self.robot, "schema": self.schema, "metrics": self.metrics,
                "plots": [str(p) for p in self.plots], "settings": self.settings, "notes": self.notes}


def load_model_dir(path: str | Path) -> ModelArtifact:
    """Read a fitted-model directory (or its ``metadata.json``) for the report.

    Needs ``metadata.json``; its schema must be ``muscle-model/1`` (a missing schema is read as that, with
    a note).  Missing metrics, plots or summary degrade to empty parts with a note.
    """
    p = Path(path)
    d = p.parent if p.is_file() else p
    meta_path = d / "metadata.json"
    if not meta_path.is_file():
        raise DataFileError(d, "no metadata.json: not a fitted-model directory")
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DataFileError(meta_path, f"not valid JSON ({e})") from e
    if not isinstance(meta, dict):
        raise DataFileError(meta_path, "not a JSON object")
    notes: list[str] = []
    schema = meta.get("schema")
    if schema is None:
        notes.append(f"metadata.json has no schema; read as {MODEL_SCHEMA}")
        schema = MODEL_SCHEMA
    elif not str(schema).startswith("muscle-model/"):
        raise DataFileError(meta_path, f"schema {schema!r} is not a fitted muscle model ({MODEL_SCHEMA})")
    elif schema != MODEL_SCHEMA:
        raise DataFileError(meta_path, f"unknown schema {schema!r}; this msk reads {MODEL_SCHEMA!r}")
    metrics = meta.get("metrics")
    if not isinstance(metrics, list):
        notes.append("metadata.json has no per-muscle metrics")
        metrics = []
    metrics = [m for m in metrics if isinstance(m, dict)]
    plots = sorted(d.glob("*.png")) + sorted(d.glob("*/*.png"))
    if not plots:
        notes.append("no PNG plots in the directory")
    summary = None
    for name in ("summary.md", "summary.txt", "README.md"):
        if (d / name).is_file():
            try:
                summary = (d / name).read_text(encoding="utf-8")[:20000]
            except (OSError, UnicodeDecodeError):
                notes.append(f"cannot read {name}")
            break
    settings = {k: v for k, v in meta.items()
                if k not in ("schema", "metrics") and isinstance(v, str | int | float | bool)}
    for k, v in meta.items():  # one level of nested settings, e.g. {"fit": {"force_band": 1.0}}
        if isinstance(v, dict) and k != "metrics":
            settings.update({f"{k}.{kk}": vv for kk, vv in v.items()
                             if isinstance(vv, str | int | float | bool)})
    return ModelArtifact(d, str(meta.get("robot", "")), str(schema), metrics, plots, settings, summary, notes,
                         meta)


# ----------------------------------------------------------------------------------------- tune-force

@dataclass
class GainSteps:
    """The simulated steps of one set of gains, shaped for :func:`msk.control.step_response.plot_steps`:
    ``steps``/``pd_steps`` map ``"small"`` and ``"large"`` to the state-feedback and PD responses; ``members``
    the muscles that share these gains (same actuator, spring and gains), ``name`` the row title."""

    name: str
    members: list[str]
    steps: dict[str, Any]
    pd_steps: dict[str, Any]


@dataclass
class ForceTuning:
    """A ``msk tune-force --json`` document or a gains file: the ECU period and per-muscle step figures
    (and, for a gains file, the simulated steps to plot)."""

    path: Path
    period: float | None
    muscles: list[dict[str, Any]]   # {"name", "step": {...}, "pd": {...}, "poles", ...} as written
    designs: list[GainSteps] = field(default_factory=list)
    robot: str = ""

    def to_json(self) -> dict[str, Any]:
        keep = ("name", "step", "pd", "poles", "poles_discrete", "k", "V")
        return {"path": str(self.path), "period": self.period,
                "muscles": [{k: m[k] for k in keep if k in m} for m in self.muscles]}


def load_tune_force(path: str | Path) -> ForceTuning:
    """Read a tune-force JSON document (``{"period": T, "muscles": [...]}``)."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DataFileError(p, f"cannot read the tune-force JSON ({e})") from e
    if not isinstance(doc, dict) or not isinstance(doc.get("muscles"), list):
        raise DataFileError(p, "not a tune-force document: no \"muscles\" list")
    muscles = [m for m in doc["muscles"] if isinstance(m, dict)]
    period = doc.get("period")
    try:
        period = float(period) if period is not None else None
    except (TypeError, ValueError):
        period = None
    return ForceTuning(p, period, muscles)


def _load_gains_file(path: Path, robot: Any) -> Any:
    from msk.control.gains import load_gains

    return load_gains(path, robot)


def gain_steps(path: str | Path) -> ForceTuning:
    """Read a gains file (schema ``gains/1``) and simulate its laws on the robot's non-linear muscles: per
    muscle the 5 -> 10 N and 5 -> 80 N steps (scaled to the muscle's range as msk tune-force does,
    :func:`msk.control.force_design.design_steps`) of the state feedback ``v_A = -k . x + V f_ref`` and of the PD
    baseline (:func:`msk.control.step_response.simulate_force_step`, the steps of ``msk tune-force``).

    The robot is the shipped one the file names; a file for another robot is refused (DataFileError).
    """
    import math
    import tomllib

    from msk.control import force_design as fd
    from msk.control import step_response as sr
    from msk.core.errors import MskError
    from msk.model.robot import load_robot

    p = Path(path)
    try:
        name = tomllib.loads(p.read_text(encoding="utf-8")).get("robot")
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise DataFileError(p, f"cannot read the gains file ({e})") from e
    if not isinstance(name, str) or not name:
        raise DataFileError(p, "the gains file names no robot (robot = \"NAME\")")
    try:
        robot = load_robot(name)
    except MskError as e:
        raise DataFileError(p, f"the gains are for robot {name!r}, which msk cannot load ({e}); the report "
                               "simulates a gains file only for a shipped robot") from e
    gs = _load_gains_file(p, robot)
    rows: list[dict[str, Any]] = []
    designs: dict[tuple[Any, ...], GainSteps] = {}
    figures: dict[tuple[Any, ...], dict[str, Any]] = {}
    for g in gs.muscles:
        m = robot.muscle(g.name)
        steps = tuple(fd.design_steps(m).items())  # the steps msk tune-force tests this muscle with
        sf = (*g.k, g.V)
        pd = (g.pd_kp, g.pd_kd, g.pd_ff)
        key = (repr(m.actuator), repr(m.spring), m.spindle_radius, g.voltage_limit, sf, pd)
        if key in designs:  # the same plant and gains: the same responses
            designs[key].members.append(g.name)
            rows.append(dict(figures[key], name=g.name))
            continue
        spec = (fd.PoleSpec(g.zeta, g.omega, g.pole3)
                if all(math.isfinite(x) for x in (g.zeta, g.omega, g.pole3)) else None)
        duration = fd._step_duration(spec) if spec is not None else 2.0  # the window of msk tune-force
        res = {law: {key_: sr.simulate_force_step(m, law_id, gains, f0, f1, period=gs.period, duration=duration,
                                                  voltage_limit=g.voltage_limit)
                     for key_, (f0, f1) in steps}
               for law, law_id, gains in (("sf", sr.STATE_FEEDBACK, sf), ("pd", sr.PD_FORCE, pd))}
        designs[key] = GainSteps(g.name, [g.name], res["sf"], res["pd"])
        label = {k: f"{f0:g}->{f1:g} N" for k, (f0, f1) in steps}
        figures[key] = {"step": {label[k]: res["sf"][k].figures.as_dict() for k, _ in steps},
                        "pd": {label[k]: res["pd"][k].figures.as_dict() for k, _ in steps}}
        rows.append(dict(figures[key], name=g.name))
    for d in designs.values():
        if len(d.members) > 1:
            d.name = f"{d.members[0]} (+{len(d.members) - 1} alike)"
    return ForceTuning(p, gs.period, rows, list(designs.values()), robot.name)


def step_figures(step: Any) -> list[tuple[str, dict[str, Any]]]:
    """The step-response figure sets of one muscle's ``step`` (or ``pd``) entry, as (label, figures).

    Accepts the documented flat dict of :data:`STEP_FIGURES`, a dict of such dicts (one per step, keyed by
    a label such as ``"5-80"``) or a list of them (labelled by ``"label"`` or ``"from"``/``"to"``).
    """
    if isinstance(step, dict):
        if any(k in step for k in STEP_FIGURES):
            return [("", step)]
        return [(str(k), v) for k, v in step.items()
                if isinstance(v, dict) and any(f in v for f in STEP_FIGURES)]
    if isinstance(step, list):
        out = []
        for i, v in enumerate(step):
            if isinstance(v, dict):
                label = v.get("label") or (f"{v['from']}->{v['to']} N" if "from" in v and "to" in v
                                           else str(i))
                out.append((str(label), v))
        return out
    return []


# -------------------------------------------------------------------------------------------- the report

@dataclass
class AnalysedRun:
    """A run log with its figures (:func:`msk.report.metrics.summarize_run`) and a short display label."""

    log: RunLog
    summary: dict[str, Any]
    label: str = ""
    rank: int = 0

    @property
    def joints(self) -> list[dict[str, Any]]:
        """The log's joints ({name, kind, nv}), inferred from its columns when the metadata lacks them."""
        return self.log.joints or infer_joints(list(self.log.frame.columns))


@dataclass
class Report:
    """Everything one ``msk report`` documents."""

    runs: list[AnalysedRun] = field(default_factory=list)
    models: list[ModelArtifact] = field(default_factory=list)
    tunings: list[ForceTuning] = field(default_factory=list)
    sweeps: list[Any] = field(default_factory=list)          # msk.io.sweep.SweepTable of each sweep/1 input

    def ranked_runs(self) -> list[AnalysedRun]:
        return sorted(self.runs, key=lambda r: r.rank)

    def to_json(self) -> dict[str, Any]:
        """The document of ``msk report --json``: ``{"runs": [{"log", "controller", "robot", "metrics",
        ...}], "models": [...], "force_tuning": [...]}``.

        ``runs`` keep the order of the command line; each has its ``rank`` (1 = best, :func:`rank_key`)
        and ``label``.  ``models`` and ``force_tuning`` appear only when such inputs were given.
        """
        doc: dict[str, Any] = {"runs": [dict(r.summary, label=r.label, rank=r.rank) for r in self.runs]}
        if self.models:
            doc["models"] = [m.to_json() for m in self.models]
        if self.tunings:
            doc["force_tuning"] = [t.to_json() for t in self.tunings]
        if self.sweeps:
            from msk.report.sweep import sweep_json

            doc["sweeps"] = [sweep_json(s) for s in self.sweeps]
        return doc


def run_labels(logs: list[RunLog]) -> list[str]:
    """Short names of runs: the controller, with the file name where two runs share a controller."""
    ctrl = [log.controller or log.path.stem for log in logs]
    labels = []
    for log, c in zip(logs, ctrl, strict=True):
        labels.append(f"{c} ({log.path.stem})" if ctrl.count(c) > 1 and c != log.path.stem else c)
    if len(set(labels)) < len(labels):  # same controller and file name in different directories
        labels = [f"{lab} #{i + 1}" for i, lab in enumerate(labels)]
    return labels


def build_report(paths: list[str | Path]) -> Report:
    """Classify and load every input (all are checked before any figure is computed), then analyse the
    runs."""
    kinds = [(Path(p), classify(p)) for p in paths]
    logs = [read_run_log(p) for p, k in kinds if k == RUN]
    models = [load_model_dir(p) for p, k in kinds if k == MODEL]
    tunings = [load_tune_force(p) if k == TUNE_FORCE else gain_steps(p) for p, k in kinds
               if k in (TUNE_FORCE, GAINS)]
    from msk.io.sweep import read_sweep

    sweeps = [read_sweep(p) for p, k in kinds if k == SWEEP]
    runs = [AnalysedRun(log, summarize_run(log), label)
            for log, label in zip(logs, run_labels(logs), strict=True)]
    order = sorted(range(len(runs)), key=lambda i: (rank_key(runs[i].summary), i))
    for rank, i in enumerate(order, start=1):
        runs[i].rank = rank
    return Report(runs, models, tunings, sweeps)
