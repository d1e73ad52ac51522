"""The one place that chooses and builds a backend (``--target sim|can``), for ``msk run`` and ``msk collect``.

    built = make_backend(robot, "can", PlantOptions(friction="high"), host_period=5e-3, seed=1,
                         can=CanOptions(interface="virtual", emulate_ecus=True), output=Path("run.parquet"))
    built.backend      # a Backend: SimBackend, or CanBackend (the CAN log next to ``output`` by default)
    built.plant        # the simulated plant behind it (the simulator's or the emulated ECUs'), None on a robot
    built.metadata     # the run log's msk.plant
    built.deviation    # --plant: the drawn plant deviation (msk.sim.deviation), else None

The app layer is the only one that knows both the simulator and the CAN driver.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from msk.backend.backend import Backend
from msk.backend.faults import Injection
from msk.core.errors import InputError
from msk.deploy.target import CanOptions
from msk.model.robot import Robot
from msk.sim.plant import Plant, PlantOptions

TARGETS = ("sim", "can")


@dataclass
class BuiltBackend:
    """A backend with what only its builder knows: the simulated plant behind it (None on a robot) and the
    description of the target for the logs' ``msk.plant``."""

    backend: Backend
    plant: Plant | None
    metadata: dict[str, Any]
    deviation: dict[str, Any] | None = None

    def log_metadata(self) -> dict[str, Any]:
        """What a run log or session records about the plant deviation (docs/contracts.md): ``msk.plant.file``
        and ``msk.plant.deviation``, or nothing without ``--plant``."""
        if self.deviation is None:
            return {}
        return {"msk.plant.file": self.deviation["file"], "msk.plant.deviation": self.deviation}


def make_backend(robot: Robot, target: str, plant: PlantOptions | None = None, host_period: float = 5e-3,
                 seed: int = 0, injections: Sequence[Injection] = (), can: CanOptions | None = None,
                 output: str | Path | None = None, deviation: str | Path | None = None) -> BuiltBackend:
    """The backend of ``target`` (``sim``: the built-in simulator with ``plant``; ``can``: the host driver on
    ``can`` (default: python-can's virtual bus), emulated ECUs with ``plant`` if asked), at ``host_period``
    [s], the simulator's noise seeded with ``seed``, the fault drills ``injections`` scheduled.  The CAN log
    defaults to ``output`` with the suffix ``.blf``.

    ``deviation`` (``--plant FILE|NAME``, docs/reality-gap.md): the simulated plant (the simulator's or the
    emulated ECUs') gets a perturbed copy of ``robot`` (:func:`msk.sim.deviation.plant_from_spec`); the host
    side, and so the controller, keeps ``robot``.  On a robot (``can`` without emulated ECUs) it is refused.
    """
    popts = plant or PlantOptions()
    if target not in TARGETS:
        raise InputError(f"--target must be sim or can, got {target!r}")
    plant_robot, drawn = robot, None
    if deviation is not None:
        if target == "can" and not (can or CanOptions()).emulate_ecus:
            raise InputError("--plant perturbs the simulated plant: on --target can it needs --emulate-ecus")
        from msk.sim.deviation import plant_from_spec

        plant_robot, popts, drawn = plant_from_spec(robot, deviation, popts)
    if target == "sim":
        from msk.sim.backend import SimBackend

        sim = SimBackend(plant_robot, popts, host_period=host_period, seed=seed, injections=injections)
        return BuiltBackend(sim, sim.plant, {**popts.to_dict(), "friction": sim.plant.friction.name,
                                             "force_sensor": sim.plant.force_sensor, "seed": seed}, drawn)
    from msk.deploy.target import can_backend, default_can_log

    copts = can or CanOptions()
    if copts.can_log is None and output is not None:
        from msk.io.outputs import fresh_name

        copts = dataclasses.replace(copts, can_log=str(fresh_name(default_can_log(output))))
    be = can_backend(robot, copts, popts, host_period, seed, list(injections), plant_robot=plant_robot)
    em = be.link.emulator
    meta: dict[str, Any] = {"interface": copts.interface, "channel": copts.channel, "emulated": em is not None,
                            "realtime": copts.realtime, "seed": seed}
    if em is not None:
        meta.update({**popts.to_dict(), "friction": em.plant.friction.name, "force_sensor": em.plant.force_sensor})
    return BuiltBackend(be, em.plant if em is not None else None, meta, drawn)
