"""The reality gap (msk/sim/deviation.py): a plant-deviation file gives the simulated plant a perturbed copy of
the robot, the same plant as an independent edit of the robot's files; a neutral file changes nothing."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from msk.core.errors import InputError
from msk.io.plant_toml import parse_plant
from msk.model.robot import load_robot, shipped_robots_dir
from msk.model.spring import Spring, series_spring_force
from msk.sim import kernels as kn
from msk.sim.deviation import perturbed_plant
from msk.sim.plant import Plant, PlantOptions

SHORT = str(Path(__file__).parents[1] / "data" / "sphere5_short.toml")
TIMING = {"step_latency", "overrun"}  # wall-clock columns of run/1


def edited_sphere5(tmp_path: Path, mass_scale: float, stiffness_scale: float) -> Path:
    """A copy of robots/sphere5 with the link's mass and inertia and every stiffness scaled by text edits."""
    d = tmp_path / "sphere5"
    shutil.copytree(shipped_robots_dir() / "sphere5", d)
    xml = (d / "sphere5.xml").read_text()
    old = 'mass="1.0" diaginertia="3.37e-3 3.37e-3 6.67e-5"'
    assert xml.count(old) == 1
    new = (f'mass="{1.0 * mass_scale!r}" diaginertia="{3.37e-3 * mass_scale!r} {3.37e-3 * mass_scale!r} '
           f'{6.67e-5 * mass_scale!r}"')
    (d / "sphere5.xml").write_text(xml.replace(old, new))
    toml = (d / "robot.toml").read_text()
    assert toml.count("stiffness = 5000.0") == 5
    (d / "robot.toml").write_text(toml.replace("stiffness = 5000.0", f"stiffness = {5000.0 * stiffness_scale!r}"))
    return d / "robot.toml"


def drive(plant: Plant, n: int = 300) -> np.ndarray:
    """Hold 20 N in m1, m2 and 5 N in the others by force control, from rest; the joint trajectory."""
    from msk.control.gains import default_ecu_gains
    from msk.ecu import low_level as ll

    plant.reset(plant.robot.skeleton.neutral(), forces=5.0)
    plant.configure_ecus(ll.MODE_FORCE_SS, default_ecu_gains(load_robot("sphere5")))
    plant.enabled[:] = True
    plant.setpoint[:, ll.S_REF] = [20.0, 20.0, 5.0, 5.0, 5.0]
    rec = plant.run_ticks(n)
    return np.hstack([rec.alpha, rec.v, rec.f_drive, rec.f_load])


def test_deterministic_file_is_the_edited_robot(sphere5, tmp_path):
    dev = parse_plant({"skeleton": {"mass_scale": 1.2}, "muscles": {"stiffness_scale": 0.8}})
    pr, opts, drawn = perturbed_plant(sphere5, dev)
    edited = load_robot(edited_sphere5(tmp_path, 1.2, 0.8))
    assert pr.skeleton.total_mass() == pytest.approx(1.2) and sphere5.skeleton.total_mass() == pytest.approx(1.0)
    assert [m.stiffness for m in pr.muscles] == [m.stiffness for m in edited.muscles] == [4000.0] * 5
    np.testing.assert_array_equal(drive(Plant(pr, opts)), drive(Plant(edited)))
    assert drawn["links"]["ball"]["mass_scale"] == 1.2
    assert drawn["muscles"]["m3"]["stiffness_scale"] == 0.8


def test_the_nominal_robot_is_not_touched(anthrob):
    before = [(m.spring, m.origin, m.actuator) for m in anthrob.muscles], anthrob.skeleton.total_mass()
    dev = parse_plant({"seed": 2, "skeleton": {"mass_scale": 1.3, "com_offset": 0.01},
                       "muscles": {"anchor_offset": 0.003, "stiffness_scale": {"normal": [1, 0.1]}},
                       "actuators": {"resistance_scale": 1.2}, "friction": {"joint_scale": 3.0},
                       "sensors": {"joint_latency": 0.01, "force_noise_scale": 2.0}})
    pr, _, _ = perturbed_plant(anthrob, dev)
    assert ([(m.spring, m.origin, m.actuator) for m in anthrob.muscles], anthrob.skeleton.total_mass()) == before
    assert pr.skeleton.total_mass() == pytest.approx(1.3 * anthrob.skeleton.total_mass())
    assert pr.muscles[0].origin != anthrob.muscles[0].origin
    assert pr.muscles[0].actuator.resistance == pytest.approx(1.2 * anthrob.muscles[0].actuator.resistance)
    assert pr.friction["low"].joint.coulomb == pytest.approx(3 * anthrob.friction["low"].joint.coulomb)
    assert pr.sensors.joints["shoulder"].latency == pytest.approx(anthrob.sensors.joints["shoulder"].latency + 0.01)
    assert pr.sensors.force_noise == pytest.approx(2 * anthrob.sensors.force_noise)


def test_random_entries_are_reproducible_and_independent(anthrob):
    raw = {"seed": 4, "muscles": {"anchor_offset": 0.002, "stiffness_scale": {"normal": [1.0, 0.1]},
                                  "length_offset": 0.001}}
    _, o1, d1 = perturbed_plant(anthrob, parse_plant(raw))
    _, o2, d2 = perturbed_plant(anthrob, parse_plant(raw))
    assert d1 == d2 and o1 == o2
    _, _, d3 = perturbed_plant(anthrob, parse_plant({**raw, "seed": 5}))
    assert d3["muscles"] != d1["muscles"]
    ks = [d1["muscles"][n]["stiffness_scale"] for n in anthrob.muscle_names]
    assert len(set(ks)) == len(ks)  # drawn per muscle
    # an override of one muscle leaves every other muscle's draws as they were
    raw2 = {**raw, "muscles": {**raw["muscles"], "biceps": {"stiffness_scale": 1.5}}}
    _, _, d4 = perturbed_plant(anthrob, parse_plant(raw2))
    assert d4["muscles"]["biceps"]["stiffness_scale"] == 1.5
    assert {k: v for k, v in d4["muscles"].items() if k != "biceps"} == \
           {k: v for k, v in d1["muscles"].items() if k != "biceps"}


def test_unknown_muscle_and_bad_drawn_values(anthrob):
    with pytest.raises(InputError, match=r"\[muscles.bicep\]: anthrob has no muscle 'bicep'"):
        perturbed_plant(anthrob, parse_plant({"muscles": {"bicep": {"tendon_friction": 0.1}}}))
    with pytest.raises(InputError, match="skeleton.mass_scale: must be positive"):
        perturbed_plant(anthrob, parse_plant({"skeleton": {"mass_scale": {"uniform": [-2.0, -1.0]}}}))


def test_plant_only_entries_reach_the_plant(sphere5):
    dev = parse_plant({"seed": 1, "muscles": {"length_offset": 0.002, "tendon_friction": 0.1,
                                              "tendon_compliance": 2e-5, "m2": {"tendon_friction": 0.3}},
                       "sensors": {"joint_offset": 0.01}})
    pr, opts, drawn = perturbed_plant(sphere5, dev, PlantOptions(friction="high"))
    p0, p = Plant(sphere5, PlantOptions(friction="high")), Plant(pr, opts)
    np.testing.assert_allclose(p.l0 - p0.l0, [drawn["muscles"][n]["length_offset"] for n in sphere5.muscle_names])
    assert np.all(p.l0 != p0.l0)
    np.testing.assert_allclose(p._mp[:, kn.MP_MUC], [0.5, 0.7, 0.5, 0.5, 0.5])
    np.testing.assert_allclose(p._mp[:, kn.MP_CT], 2e-5)
    # the tendon still holds the force it was reset to (Eq. 4.30 with the cable stretch)
    p.reset(sphere5.skeleton.neutral(), forces=10.0)
    np.testing.assert_allclose(p.f_drive, 10.0, rtol=1e-12)
    # the joint sensor reads the drawn constant offset
    from msk.sim.rig import SimRig

    rig = SimRig(pr, opts)
    rig.reset(None, 5.0)
    rv = np.array(drawn["joints"]["ball"]["offset"])
    q = rig.joints().alpha
    assert np.linalg.norm(rv) > 0
    ang = 2 * np.arctan2(np.linalg.norm(q[:3]), q[3])
    assert ang == pytest.approx(np.linalg.norm(rv), rel=1e-5)
    with pytest.raises(InputError, match=r"mu_c = 1.1 .* must be in \[0, 1\)"):
        Plant(sphere5, PlantOptions(friction="high", tendon_friction=(0.7,) * 5))


@pytest.mark.parametrize("b", [0.0, 50.0])
def test_series_compliance(b):
    """f solves g^-1(f) + c f = dx; c = 0 is the spring alone."""
    s = Spring(5000.0, b)
    for dx in (0.0, 1e-4, 3e-3, 1e-2):
        assert series_spring_force(5000.0, b, 0.0, dx) == float(s.force(dx))
        f = series_spring_force(5000.0, b, 2e-5, dx)
        assert float(s.expansion(f)) + 2e-5 * f == pytest.approx(dx, rel=1e-10, abs=1e-15)
    if b == 0.0:  # linear: the series stiffness 1 / (1/K + c)
        assert series_spring_force(5000.0, 0.0, 2e-5, 1e-3) == pytest.approx(1e-3 / (1 / 5000.0 + 2e-5))
    assert series_spring_force(5000.0, b, 2e-5, -1e-3) == 0.0


def _frame(log):
    import pandas as pd

    f = pd.read_parquet(log)
    return f[[c for c in f.columns if c not in TIMING]]


def test_neutral_file_is_bit_for_bit_no_file(tmp_path):
    import tomli_w

    from msk.app.run import RunConfig, execute_run
    from msk.io.plant_toml import neutral_table

    f = tmp_path / "neutral.toml"
    f.write_bytes(tomli_w.dumps(neutral_table()).encode())
    base = dict(controller="dsc", robot="sphere5", jacobian="geometric", trajectory=SHORT)
    a = execute_run(RunConfig(**base, output=str(tmp_path / "a.parquet")))
    b = execute_run(RunConfig(**base, output=str(tmp_path / "b.parquet"), plant=str(f)))
    assert a.extra["plant"] is None and b.extra["plant"]["file"] == str(f)
    fa, fb = _frame(a.log), _frame(b.log)
    assert list(fa.columns) == list(fb.columns) and len(fa) == 400
    for c in fa.columns:
        np.testing.assert_array_equal(fa[c].to_numpy(), fb[c].to_numpy(), err_msg=c)


@pytest.mark.slow
def test_run_with_the_file_is_the_run_on_the_edited_robot(tmp_path):
    """msk run --plant (mass x1.2, stiffness x0.8) == the nominal controller on an edited copy of sphere5."""
    from msk.app.run import RunConfig, execute_run, prepare_run, run_controller
    from msk.sim.backend import SimBackend

    f = tmp_path / "p.toml"
    f.write_text("[skeleton]\nmass_scale = 1.2\n[muscles]\nstiffness_scale = 0.8\n")
    base = dict(controller="dsc", robot="sphere5", jacobian="geometric", trajectory=SHORT)
    a = execute_run(RunConfig(**base, output=str(tmp_path / "a.parquet"), plant=str(f)))
    run = prepare_run(RunConfig(**base, output=str(tmp_path / "b.parquet")))
    run.backend.shutdown()
    nominal = run.backend
    edited = load_robot(edited_sphere5(tmp_path, 1.2, 0.8))
    backend = SimBackend(edited, nominal.options, host_period=nominal.host_period, seed=0)
    b = run_controller(run.robot, run.controller, backend, run.trajectory, run.output, "sim", run.observer,
                       metadata=run.metadata)
    fa, fb = _frame(a.log), _frame(b.log)
    for c in fa.columns:
        np.testing.assert_array_equal(fa[c].to_numpy(), fb[c].to_numpy(), err_msg=c)
    assert a.metrics == b.metrics
