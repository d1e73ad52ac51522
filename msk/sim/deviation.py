"""The reality gap: a simulated plant that differs from the robot's description (``msk run --plant``).

:func:`perturbed_plant` turns a plant-deviation file (:mod:`msk.io.plant_toml`, docs/contracts.md) into a
perturbed *copy* of the :class:`~msk.model.robot.Robot` plus the plant-only :class:`~msk.sim.plant.PlantOptions`
entries; only the simulated plant gets them.  The controller, the fitted model and the gains keep the nominal
description.  What each entry does (docs/reality-gap.md):

* skeleton.mass_scale: each link's mass and rotational inertia (about its centre of mass) times the factor,
  on a copy of the Pinocchio model (the Eq. 4.14 H(alpha), C and tau_G all scale with it);
* skeleton.com_offset: each link's centre of mass moved by N(0, std) per axis of its joint frame [m];
* muscles.anchor_offset: every origin and insertion point moved by N(0, std) per axis of its body frame
  [m] (wrap obstacles stay);
* muscles.stiffness_scale: the elastic element's K0 and hardening b times the factor, so its local stiffness
  K(f) = K0 + b f (Eq. 6.27) is scaled at every force;
* muscles.length_offset: each tendon N(0, std) longer than described [m], added to l0 of Eq. 4.30;
* muscles.tendon_friction: the routing friction mu_c of Section 6.1.4 (Eq. A.57, f_n proportional to f)
  added to the friction preset's;
* muscles.tendon_compliance: a cable compliance [m/N] in series with the elastic element;
* actuators.resistance_scale, torque_constant_scale: R_A and c_M of each muscle's motor (Eq. 4.18-4.20);
* friction.joint_scale: the viscous, static and Coulomb coefficients of Eq. A.61 of every preset;
* friction.tendon_epsilon_scale: the half width eps_t [m/s] of the routing friction's linear zone
  (PlantOptions.tendon_epsilon) times the factor: smaller is closer to true Coulomb sticking, where a tendon
  at rest holds any force difference up to mu_c f;
* sensors.joint_offset: a constant offset N(0, std) of each joint sensor [rad] (per rotation-vector axis
  for a spherical joint); sensors.joint_latency: added to each joint sensor's latency [s];
  sensors.force_noise_scale: the force sensors' noise std times the factor.

Random draws: each entry has its own generator, ``numpy.random.default_rng([seed, crc32(key), item])``, item
the index of the link, muscle or joint (robot order), so adding an entry or a [muscles.NAME] override does
not change the other draws.  A distribution (``{normal = ...}``) is drawn per item wherever the entry applies
to many (a link's mass scale, a muscle's stiffness scale), once for friction.joint_scale and
sensors.force_noise_scale.
"""

from __future__ import annotations

import dataclasses
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from msk.core.errors import InputError
from msk.io.plant_toml import Dist, PlantDeviation, Value, check_value, load_plant, resolve_plant_path
from msk.model.friction import FrictionPreset
from msk.model.robot import Anchor, JointSensor, Robot
from msk.model.skeleton import Skeleton
from msk.model.spring import Spring
from msk.sim.plant import PlantOptions


class _Draws:
    """The generators of one plant-deviation file (see module docstring)."""

    def __init__(self, dev: PlantDeviation) -> None:
        self.dev = dev

    def rng(self, key: str, item: int) -> np.random.Generator:
        return np.random.default_rng([self.dev.seed, zlib.crc32(key.encode()), item])

    def value(self, v: Value, rng: np.random.Generator, where: str) -> float:
        x = v.draw(rng) if isinstance(v, Dist) else float(v)
        check_value(self.dev.path, where, x)
        return x


def _r(x: float) -> float:
    """A drawn value for the record (full precision: the record reproduces the plant)."""
    return float(x)


def perturbed_plant(robot: Robot, dev: PlantDeviation,
                    options: PlantOptions | None = None) -> tuple[Robot, PlantOptions, dict[str, Any]]:
    """The plant of ``dev``: a perturbed copy of ``robot`` (the original is not touched), ``options`` with the
    plant-only deviations, and the drawn values (for the run summary and the log's metadata)."""
    options = options or PlantOptions()
    d = _Draws(dev)
    unknown = sorted(set(dev.muscle_overrides) - set(robot.muscle_names))
    if unknown:
        raise InputError(f"{dev.path}: [muscles.{unknown[0]}]: {robot.name} has no muscle {unknown[0]!r} "
                         f"(muscles: {', '.join(robot.muscle_names)})")
    drawn: dict[str, Any] = {"file": dev.path, "seed": dev.seed}

    # ---- skeleton: masses, inertias, centres of mass on a copy of the Pinocchio model
    model = pin.Model(robot.skeleton.model)
    links: dict[str, Any] = {}
    for j in range(1, model.njoints):
        name = str(model.names[j])
        s = d.value(dev.value("skeleton", "mass_scale"), d.rng("skeleton.mass_scale", j), "skeleton.mass_scale")
        rng = d.rng("skeleton.com_offset", j)
        std = d.value(dev.value("skeleton", "com_offset"), rng, "skeleton.com_offset")
        off = rng.normal(0.0, std, 3) if std > 0 else np.zeros(3)
        ine = model.inertias[j]
        model.inertias[j] = pin.Inertia(ine.mass * s, np.asarray(ine.lever) + off, np.asarray(ine.inertia) * s)
        links[name] = {"mass_scale": _r(s), "com_offset": [_r(x) for x in off]}
    skeleton = Skeleton(model, robot.skeleton.source)
    drawn["links"] = links

    # ---- muscles and their actuators
    muscles = []
    mus_drawn: dict[str, Any] = {}
    per: dict[str, list[float]] = {"tendon_friction": [], "tendon_compliance": [], "length_offset": []}
    for i, mu in enumerate(robot.muscles):
        def val(key: str, rng: np.random.Generator | None = None, _i: int = i, _n: str = mu.name) -> float:
            return d.value(dev.muscle_value(_n, key), rng if rng is not None else d.rng(f"muscles.{key}", _i),
                           f"muscles.{_n}.{key}" if key in dev.muscle_overrides.get(_n, {}) else f"muscles.{key}")

        rng = d.rng("muscles.anchor_offset", i)
        std = val("anchor_offset", rng)
        o_off = rng.normal(0.0, std, 3) if std > 0 else np.zeros(3)
        i_off = rng.normal(0.0, std, 3) if std > 0 else np.zeros(3)
        ks = val("stiffness_scale")
        rng = d.rng("muscles.length_offset", i)
        std = val("length_offset", rng)
        dl = float(rng.normal(0.0, std)) if std > 0 else 0.0
        per["length_offset"].append(dl)
        per["tendon_friction"].append(val("tendon_friction"))
        per["tendon_compliance"].append(val("tendon_compliance"))
        rs = d.value(dev.value("actuators", "resistance_scale"), d.rng("actuators.resistance_scale", i),
                     "actuators.resistance_scale")
        cs = d.value(dev.value("actuators", "torque_constant_scale"), d.rng("actuators.torque_constant_scale", i),
                     "actuators.torque_constant_scale")
        act = dataclasses.replace(mu.actuator, resistance=mu.actuator.resistance * rs,
                                  torque_constant=mu.actuator.torque_constant * cs)
        spring = Spring(mu.spring.stiffness * ks, mu.spring.hardening * ks)
        origin = Anchor(mu.origin.body, tuple(float(a) for a in np.asarray(mu.origin.point) + o_off))
        insertion = Anchor(mu.insertion.body, tuple(float(a) for a in np.asarray(mu.insertion.point) + i_off))
        muscles.append(dataclasses.replace(mu, actuator=act, spring=spring, origin=origin, insertion=insertion))
        mus_drawn[mu.name] = {"origin_offset": [_r(x) for x in o_off], "insertion_offset": [_r(x) for x in i_off],
                              "stiffness_scale": _r(ks), "length_offset": _r(dl),
                              "tendon_friction": _r(per["tendon_friction"][-1]),
                              "tendon_compliance": _r(per["tendon_compliance"][-1]),
                              "resistance_scale": _r(rs), "torque_constant_scale": _r(cs)}
    drawn["muscles"] = mus_drawn

    # ---- joint friction (every preset)
    js = d.value(dev.value("friction", "joint_scale"), d.rng("friction.joint_scale", 0), "friction.joint_scale")
    friction = {name: FrictionPreset(p.name, dataclasses.replace(p.joint, viscous=p.joint.viscous * js,
                                                                   static=p.joint.static * js,
                                                                   coulomb=p.joint.coulomb * js), p.muscle)
                for name, p in robot.friction.items()}
    drawn["joint_friction_scale"] = _r(js)
    es = d.value(dev.value("friction", "tendon_epsilon_scale"), d.rng("friction.tendon_epsilon_scale", 0),
                 "friction.tendon_epsilon_scale")
    drawn["tendon_epsilon"] = _r(options.tendon_epsilon * es)

    # ---- sensors
    sk = robot.skeleton
    joint_offset = np.zeros(sk.nv)
    sensors_j = dict(robot.sensors.joints)
    j_drawn: dict[str, Any] = {}
    for n, j in enumerate(sk.joints):
        rng = d.rng("sensors.joint_offset", n)
        std = d.value(dev.value("sensors", "joint_offset"), rng, "sensors.joint_offset")
        if std > 0:
            joint_offset[j.idx_v:j.idx_v + j.nv] = rng.normal(0.0, std, j.nv)
        lat = d.value(dev.value("sensors", "joint_latency"), d.rng("sensors.joint_latency", n),
                      "sensors.joint_latency")
        if lat != 0.0:
            spec = sensors_j.get(j.name, JointSensor())
            sensors_j[j.name] = dataclasses.replace(spec, latency=spec.latency + lat)
        j_drawn[j.name] = {"offset": [_r(x) for x in joint_offset[j.idx_v:j.idx_v + j.nv]],
                           "latency_added": _r(lat)}
    fn = d.value(dev.value("sensors", "force_noise_scale"), d.rng("sensors.force_noise_scale", 0),
                 "sensors.force_noise_scale")
    sensors = dataclasses.replace(robot.sensors, joints=sensors_j, force_noise=robot.sensors.force_noise * fn)
    drawn["joints"] = j_drawn
    drawn["force_noise_scale"] = _r(fn)

    plant_robot = dataclasses.replace(robot, skeleton=skeleton, muscles=tuple(muscles), friction=friction,
                                      sensors=sensors, notes=list(robot.notes))
    opts = dataclasses.replace(options, tendon_friction=tuple(per["tendon_friction"]),
                               tendon_compliance=tuple(per["tendon_compliance"]),
                               length_offset=tuple(per["length_offset"]),
                               joint_offset=tuple(float(x) for x in joint_offset),
                               tendon_epsilon=options.tendon_epsilon * es)
    return plant_robot, opts, drawn


def plant_from_spec(robot: Robot, spec: str | Path | None, options: PlantOptions | None = None
                    ) -> tuple[Robot, PlantOptions, dict[str, Any] | None]:
    """``--plant FILE|NAME`` (None: the nominal plant): the plant robot, its options and the drawn values."""
    options = options or PlantOptions()
    if spec is None:
        return robot, options, None
    path = resolve_plant_path(spec, robot.directory)
    return perturbed_plant(robot, load_plant(path), options)


__all__ = ["perturbed_plant", "plant_from_spec"]
