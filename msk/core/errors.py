"""The one exception family of msk.

Library code raises subclasses of :class:`MskError`; the CLI turns them into one
line on stderr and an exit code (:attr:`MskError.exit_code`): 2 for bad input or
usage, 1 for a job that failed (a fault, a bound exceeded).  Foreign exceptions
(Pinocchio, pyarrow, python-can, torch, ...) are wrapped with ``raise ... from e``
so that callers never see a backend's types.
"""

from __future__ import annotations

from pathlib import Path


class MskError(Exception):
    """Root of all msk errors."""

    exit_code: int = 2

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


class InputError(MskError):
    """Bad input or usage: a missing file, a wrong option value (exit 2)."""


class RobotDescriptionError(InputError):
    """A robot description (robot.toml or its skeleton) is malformed.

    The message names the file, the field and what is wrong with it.
    """

    def __init__(self, path: str | Path, field: str | None, problem: str) -> None:
        self.path = str(path)
        self.field = field
        self.problem = problem
        where = f"{self.path}: {field}: " if field else f"{self.path}: "
        super().__init__(where + problem)


class DataFileError(InputError):
    """A data file (session, run log, model directory, gains) is not what was expected."""

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class DesignError(InputError):
    """A controller design request that cannot be satisfied (unstable poles, uncontrollable model)."""


class FaultError(MskError):
    """A job that started but failed: a plant fault, a diverging state, a bound exceeded (exit 1)."""

    exit_code = 1

    def __init__(self, kind: str, message: str, t: float | None = None, source: str | None = None,
                 t_motors_off: float | None = None) -> None:
        self.kind = kind
        self.t = t
        self.source = source
        #: robot time [s] by which every motor was off (default: ``t``, when the fault was detected)
        self.t_motors_off = t if t_motors_off is None else t_motors_off
        super().__init__(message)
