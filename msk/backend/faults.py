"""Fault drills: ``--inject KIND[:ARG]@T`` (docs/contracts.md), shared by the simulator and the CAN target.

* ``heartbeat-loss``: the host stops broadcasting its HeartBeatMsg; every ECU must be in Error, motors off,
  within 200 ms (+ one period) of the last heartbeat (Fig. B.1);
* ``ecu-silent:NODE``: the ECU of that node stops answering; the host must notice within 3 periods and
  switch every muscle off;
* ``sensor-nan:MUSCLE``: that muscle's force sensor reads NaN; a fault, and no NaN may reach a command;
* ``bus-garbage``: malformed frames on the bus (unknown identifiers, wrong lengths); counted and ignored by
  the host and the ECUs, the run completes (CAN target only: the simulator has no bus).
"""

from __future__ import annotations

from dataclasses import dataclass

from msk.core.errors import InputError
from msk.model.robot import Robot

INJECTION_KINDS = ("heartbeat-loss", "ecu-silent", "sensor-nan", "bus-garbage")


@dataclass(frozen=True)
class Injection:
    """A fault to inject at robot time ``t`` [s]: ``kind`` with an optional ``arg`` (a node or a muscle)."""

    kind: str
    t: float
    arg: str | None = None

    @staticmethod
    def parse(spec: str) -> Injection:
        """``KIND[:ARG]@T``, e.g. ``heartbeat-loss@2.0``, ``ecu-silent:3@1.5``, ``sensor-nan:biceps@4``."""
        if "@" not in spec:
            raise InputError(f"--inject {spec!r}: expected KIND[:ARG]@T, e.g. heartbeat-loss@2.0")
        what, _, t_s = spec.rpartition("@")
        kind, _, arg = what.partition(":")
        if kind not in INJECTION_KINDS:
            raise InputError(f"--inject {spec!r}: unknown fault kind {kind!r}; valid: {', '.join(INJECTION_KINDS)}")
        try:
            t = float(t_s)
        except ValueError:
            raise InputError(f"--inject {spec!r}: {t_s!r} is not a time in seconds") from None
        if kind in ("ecu-silent", "sensor-nan") and not arg:
            raise InputError(f"--inject {spec!r}: {kind} needs an argument ({kind}:NODE@T or {kind}:MUSCLE@T)")
        return Injection(kind, t, arg or None)


def validate_injection(robot: Robot, inj: Injection, target: str) -> None:
    """Refuse (exit 2) an injection that names no ECU node or muscle of ``robot``, or that ``target``
    (``sim`` or ``can``) cannot stage."""
    if inj.kind == "ecu-silent":
        nodes = {mu.ecu_node for mu in robot.muscles}
        if not (inj.arg or "").isdigit() or int(inj.arg or -1) not in nodes:
            raise InputError(f"--inject ecu-silent:{inj.arg}: no ECU node {inj.arg!r}; nodes: "
                             f"{', '.join(str(n) for n in sorted(nodes))}")
    if inj.kind == "sensor-nan" and inj.arg not in robot.muscle_names:
        raise InputError(f"--inject sensor-nan:{inj.arg}: unknown muscle; muscles: "
                         f"{', '.join(robot.muscle_names)}")
    if inj.kind == "bus-garbage" and target != "can":
        raise InputError("--inject bus-garbage: the simulator has no bus; use --target can "
                         "(e.g. --target can --interface virtual --emulate-ecus)")
