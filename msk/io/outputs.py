"""The rules every command follows before it writes a file (docs/contracts.md "Outputs"):

1. no output is one of the command's own inputs (the same file, by ``os.path.samefile`` or the resolved
   path, or a file inside an input directory such as a fitted-model directory or a robot's trajectories/);
2. no two outputs of one command name the same file (``-o`` and ``--emit-c``, ``--plot``, ``--can-log``);
3. a recording (``msk collect``/``msk run`` ``-o``, an explicit ``--can-log``) never replaces an existing
   file unless ``--overwrite`` is given, nor a journal of an interrupted recording that holds rows;
4. a file the command chooses itself (the default run log ``msk-run-ROBOT-CONTROLLER.parquet``, the default
   CAN log ``OUTPUT.blf``) never replaces anything: :func:`fresh_name` picks ``NAME-2.EXT``, ``NAME-3.EXT``...

Breaking one of them is bad input: :class:`InputError` (exit 2) naming both files, before anything is written.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from pathlib import Path

from msk.core.errors import InputError
from msk.io.parquet import check_no_journal, journal_path
from msk.model.robot import Robot

#: An (option or role, path) pair: ``("--gains", Path("g.toml"))``; a None path is skipped.
Named = tuple[str, "str | Path | None"]


def robot_inputs(robot: Robot, everything: bool = True) -> list[tuple[str, Path]]:
    """The files of a robot's description a command reads: robot.toml, its skeleton, control.toml and the
    trajectories/ directory; with ``everything`` also the shipped gains.toml and model/ directory (what
    ``msk run`` and ``msk collect`` read by default)."""
    d = robot.directory
    items = [("robot.toml", robot.path), ("the skeleton", Path(robot.skeleton.source)),
             ("control.toml", d / "control.toml"), ("the trajectories directory", d / "trajectories")]
    if everything:
        items += [("the robot's gains.toml", d / "gains.toml"), ("the robot's model directory", d / "model")]
    return [(what, Path(p)) for what, p in items]


def _same(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return a.resolve() == b.resolve()


def _inside(path: Path, directory: Path) -> bool:
    if not directory.is_dir():
        return False
    try:
        return path.resolve().is_relative_to(directory.resolve())
    except OSError:  # pragma: no cover
        return False


def check_outputs(outputs: Sequence[Named], inputs: Iterable[Named] = (), overwrite: bool = False,
                  recordings: Iterable[str] = ()) -> None:
    """Enforce rules 1-3 of the module docstring.

    ``outputs``/``inputs``: (option, path) pairs (None paths skipped); ``recordings``: the options among
    ``outputs`` that an existing file blocks unless ``overwrite``.
    """
    outs = [(o, Path(p)) for o, p in outputs if p is not None]
    ins = [(i, Path(p)) for i, p in inputs if p is not None]
    for o, p in outs:
        for i, q in ins:
            if _same(p, q):
                raise InputError(f"{o} {p} is an input of this command ({i} {q}); writing it would destroy "
                                 "that input: choose another output name")
            if _inside(p, q):
                raise InputError(f"{o} {p} is inside an input directory of this command ({i} {q}); writing "
                                 "it could destroy an input: choose another output name")
    for k, (o, p) in enumerate(outs):
        for o2, p2 in outs[k + 1:]:
            if _same(p, p2):
                raise InputError(f"{o} {p} and {o2} {p2} name the same file: give each output its own name")
    rec = set(recordings)
    for o, p in outs:
        if o not in rec:
            continue
        if p.is_dir():
            raise InputError(f"{o} {p}: is a directory")
        if p.exists() and not overwrite:
            raise InputError(f"{o} {p}: exists; give --overwrite to replace it, or choose another name")
        try:
            check_no_journal(p)
        except InputError as e:
            raise InputError(f"{o} {e.message}") from e


def fresh_name(path: str | Path) -> Path:
    """``path`` if neither it nor its journal exists, else the first free ``STEM-2.EXT``, ``STEM-3.EXT``...
    in the same directory (``msk-run-anthrob-dsc.parquet`` -> ``msk-run-anthrob-dsc-2.parquet``)."""
    p = Path(path)

    def free(c: Path) -> bool:
        return not c.exists() and not journal_path(c).exists()

    if free(p):
        return p
    k = 2
    while True:
        c = p.with_name(f"{p.stem}-{k}{p.suffix}")
        if free(c):
            return c
        k += 1
