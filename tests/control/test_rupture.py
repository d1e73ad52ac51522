"""msk.control.rupture: the rupture watch on synthetic measurements of the Anthrob: no alarm on noisy nominal
forces or a one-period dip; a lost tendon out of the distribution within two periods; a rupture once the
spindle took up 15 mm (switched off, degraded); a slip re-tensions (back in, no event); a muscle the others
cannot replace stops the run."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from msk.backend.backend import Measurement
from msk.backend.events import EventLog
from msk.backend.faults import Injection
from msk.control.force_distribution import ForceDistributor
from msk.control.rupture import PERIODS, TAKE_UP, RuptureWatch
from msk.core.errors import FaultError
from msk.model.path import MusclePaths

DT = 0.005


class FakeBackend:
    def __init__(self):
        self.off: list[int] = []
        self.t = 0.0

    def switch_off(self, i):
        self.off.append(i)


@pytest.fixture
def rig(anthrob):
    ctl = SimpleNamespace(robot=anthrob, kin=MusclePaths(anthrob), distributor=ForceDistributor.from_robot(anthrob))
    be = FakeBackend()
    return anthrob, ctl, be, RuptureWatch(ctl, be)


def _meas(robot, t, force, theta, theta_dot, alpha=None):
    sk = robot.skeleton
    a = np.array([0.0, 0.0, 0.0, 1.0, 0.6]) if alpha is None else alpha
    m = len(robot.muscles)
    return Measurement(t, a, np.zeros(sk.nv), np.zeros(2), np.ones(2, dtype=bool), np.asarray(theta, float),
                       np.asarray(theta_dot, float), np.asarray(force, float), np.zeros(m), np.zeros(m))


def test_no_alarm_on_noisy_nominal_forces_or_a_one_period_dip(rig):
    robot, ctl, be, watch = rig
    m = len(robot.muscles)
    rng = np.random.default_rng(0)
    events = EventLog()
    ref = np.full(m, 2.0)
    theta = np.zeros(m)
    for k in range(2000):  # forces at the floor, the sensor noise, spindles winding and unwinding fast
        thd = rng.normal(0.0, 5.0, m)
        theta += thd * DT
        watch(k * DT, _meas(robot, k * DT, ref + rng.normal(0.0, 0.05, m), theta, thd), ref, events)
    # one period with the force gone (a glitch) and the next one back
    f = ref.copy()
    f[8] = 0.0
    watch(10.0, _meas(robot, 10.0, f, theta, np.full(m, 3.0)), ref, events)
    watch(10.005, _meas(robot, 10.005, ref, theta, np.full(m, 3.0)), ref, events)
    # a force loop that asks for nothing (NaN: a position controller) is not watched
    watch(10.01, _meas(robot, 10.01, np.zeros(m), theta, np.full(m, 3.0)), np.full(m, np.nan), events)
    watch(10.015, _meas(robot, 10.015, np.zeros(m), theta, np.full(m, 3.0)), np.full(m, np.nan), events)
    assert len(events) == 0 and watch.lost_count == 0 and ctl.distributor.active.all() and be.off == []


def _speeds(n: int) -> np.ndarray:
    """The spindle of a tendon that pulls on nothing: speeding up (2.5, 5 rad/s), then at 7 rad/s."""
    return np.minimum(2.5 * (np.arange(n) + 1.0), 7.0)


def _feed(robot, watch, i, events, t0, n, ref=5.0, force_back=None):
    """One taut period of every muscle at ``t0``, then ``n`` periods of muscle ``i`` pulling on nothing (force
    0.01 N, the spindle speeding up as :func:`_speeds`), the force back at 3 N from period ``force_back`` on.
    Returns the periods' times and muscle ``i``'s spindle angles."""
    m = len(robot.muscles)
    f_ref = np.full(m, ref)
    theta = np.zeros(m)
    watch(t0, _meas(robot, t0, f_ref, theta, np.zeros(m)), f_ref, events)
    ts, th = [], []
    for k, w in enumerate(_speeds(n)):
        theta[i] += w * DT
        f = np.full(m, ref)
        f[i] = 0.01 if force_back is None or k < force_back else 3.0
        t = t0 + (k + 1) * DT
        thd = np.zeros(m)
        thd[i] = w
        watch(t, _meas(robot, t, f, theta, thd), f_ref, events)
        ts.append(t)
        th.append(theta[i])
    return np.array(ts), np.array(th)


def test_a_rupture_is_lost_in_two_periods_and_switched_off_after_the_take_up(rig):
    robot, ctl, be, watch = rig
    i = robot.muscle_names.index("biceps")
    events = EventLog([Injection("rupture", 12.0, "biceps")])
    # the collapse and one more period: lost at the second, out of the distribution, held at f_min
    _feed(robot, watch, i, events, 12.0, PERIODS)
    assert watch.lost_count == 1 and not ctl.distributor.active[i] and ctl.distributor.active.sum() == 10
    assert ctl.distributor.f_min[i] == ctl.distributor.f_max[i] == robot.muscles[i].force_min
    assert be.off == [] and len(events) == 0


def test_the_rupture_is_switched_off_once_the_spindle_took_up_15_mm(rig):
    robot, ctl, be, watch = rig
    i = robot.muscle_names.index("biceps")
    events = EventLog([Injection("rupture", 12.0, "biceps")])
    ts, th = _feed(robot, watch, i, events, 12.0, 200)
    # the arm is still, so the path length does not change: the take-up is R_S (theta - theta_lost), from
    # the period the tendon was lost (the PERIODS-th); the first period it exceeds 15 mm, worked out here
    take = robot.muscles[i].spindle_radius * (th - th[PERIODS - 1])
    k_off = int(np.argmax(take > TAKE_UP))
    assert be.off == [i]
    (ev,) = events.events
    assert (ev.kind, ev.muscle, ev.t, ev.action) == ("rupture", "biceps", 12.0, "degraded")
    assert ev.t_detected == pytest.approx(ts[PERIODS - 1]) == pytest.approx(12.0 + PERIODS * DT)
    assert not ctl.distributor.active[i] and ctl.distributor.f_max[i] == 0.0  # off: no hold any more
    assert watch.summary() == {"lost": 1, "retensioned": 0, "off": {"biceps": pytest.approx(ts[k_off])}}


def test_a_gradual_fall_or_a_spindle_not_speeding_up_is_no_rupture(rig):
    robot, ctl, be, watch = rig
    m = len(robot.muscles)
    i = robot.muscle_names.index("biceps")
    events = EventLog()
    ref = np.full(m, 5.0)
    # the force falls over several periods (a tendon whose path shortens faster than the motor winds)
    for k, fi in enumerate([2.0, 1.2, 0.8, 0.4, 0.1, 0.0, 0.0, 0.0]):
        f = ref.copy()
        f[i] = fi
        thd = np.zeros(m)
        thd[i] = 1.0 + k
        watch(k * DT, _meas(robot, k * DT, f, np.zeros(m), thd), ref, events)
    assert watch.lost_count == 0
    # an abrupt collapse, but the spindle slows down (its motor is not pulling on nothing)
    for k, (fi, w) in enumerate([(5.0, 6.0), (0.0, 5.0), (0.0, 4.0), (0.0, 3.0)]):
        f = ref.copy()
        f[i] = fi
        thd = np.zeros(m)
        thd[i] = w
        watch(1.0 + k * DT, _meas(robot, 1.0 + k * DT, f, np.zeros(m), thd), ref, events)
    assert watch.lost_count == 0 and ctl.distributor.active.all()


def test_a_slip_re_tensions_and_comes_back(rig):
    robot, ctl, be, watch = rig
    i = robot.muscle_names.index("biceps")
    events = EventLog()
    _feed(robot, watch, i, events, 8.0, 20, force_back=18)  # slack for 90 ms, then taut again
    assert watch.lost_count == 1 and watch.retensioned == 1
    assert ctl.distributor.active.all() and be.off == [] and len(events) == 0


def test_a_muscle_the_others_cannot_replace_stops_the_run(rig):
    robot, ctl, be, watch = rig
    i = robot.muscle_names.index("triceps")  # the only elbow extensor
    events = EventLog()
    with pytest.raises(FaultError, match="not tendon controllable") as e:
        _feed(robot, watch, i, events, 8.0, 200)
    assert watch.lost_count == 1 and ctl.distributor.active.all()  # no degraded mode: it stayed in
    assert e.value.kind == "rupture" and be.off == [i]
    (ev,) = events.events
    assert ev.action == "stopped" and ev.muscle == "triceps" and ev.t is None


CONTROLLERS = ("cmv", "cfc", "cmp", "backstepping", "dsc", "dsc-jf", "dsc-mf", "dsc-adaptive")


def _nominal(tmp_path, controller, robot, plant=None, trajectory=None, jacobian=None):
    from msk.app.run import RunConfig, execute_run

    res = execute_run(RunConfig(controller=controller, robot=robot, plant=plant, trajectory=trajectory,
                                jacobian=jacobian, output=str(tmp_path / f"{controller}-{robot}-{plant}.parquet")))
    return res.to_dict()


@pytest.mark.parametrize("controller", ["cfc", "dsc", "dsc-adaptive"])
def test_no_false_alarm_on_sphere5(tmp_path, controller):
    """A nominal run under the shipped sensor noise: no tendon is ever lost, no event."""
    from pathlib import Path

    short = str(Path(__file__).parents[1] / "data" / "sphere5_short.toml")
    d = _nominal(tmp_path, controller, "sphere5", trajectory=short, jacobian="geometric")
    assert d["events"] == [] and d["tendons"] == {"lost": 0, "retensioned": 0, "off": {}}


@pytest.mark.slow
@pytest.mark.parametrize("robot,plant", [("anthrob", None), ("anthrob", "real"), ("sphere5", None)])
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_no_false_alarm_in_any_nominal_run(tmp_path, controller, robot, plant):
    """Every controller along the robot's whole default trajectory, with the shipped sensor noise, on the
    nominal and (Anthrob) the realistic plant of robots/anthrob/plants/real.toml: no tendon lost, no event
    (measured: docs/adaptation.md "Rupture and slip")."""
    d = _nominal(tmp_path, controller, robot, plant)
    assert d["events"] == [] and d["tendons"]["lost"] == 0 and d["tendons"]["off"] == {}


def test_a_tendon_torn_while_slack_is_found_by_its_take_up(rig):
    """No collapse to see (the force was already 0): slack while its loop pulls, the spindle winding; a
    rupture once it has taken up 15 mm since the spell began (worked out here), not before."""
    robot, ctl, be, watch = rig
    m = len(robot.muscles)
    i = robot.muscle_names.index("biceps")
    events = EventLog([Injection("rupture", 3.0, "biceps")])
    f_ref = np.full(m, 5.0)
    theta = np.zeros(m)
    ts, th = [], []
    for k in range(400):
        t = 3.0 + k * DT
        thd = np.zeros(m)
        thd[i] = 2.0                          # winding steadily: no speed-up signature either
        theta[i] += thd[i] * DT
        f = f_ref.copy()
        f[i] = 0.0
        watch(t, _meas(robot, t, f, theta, thd), f_ref, events)
        ts.append(t)
        th.append(theta[i])
        if be.off:
            break
    take = robot.muscles[i].spindle_radius * (np.array(th) - th[0])
    k_off = int(np.argmax(take > TAKE_UP))
    assert be.off == [i] and len(ts) == k_off + 1
    (ev,) = events.events
    assert (ev.kind, ev.muscle, ev.action) == ("rupture", "biceps", "degraded")
    assert ev.t_detected == pytest.approx(ts[k_off])


def test_a_slack_tendon_that_is_taut_again_is_no_rupture(rig):
    robot, ctl, be, watch = rig
    m = len(robot.muscles)
    i = robot.muscle_names.index("biceps")
    events = EventLog()
    f_ref = np.full(m, 5.0)
    theta = np.zeros(m)
    for rep in range(20):                     # spells of 13.5 mm take-up each (R_S 6 mm), taut again between
        for k in range(60):
            t = rep + k * DT
            thd = np.zeros(m)
            thd[i] = 9.0
            theta[i] += thd[i] * DT
            f = f_ref.copy()
            f[i] = 0.0 if k < 50 else 3.0
            watch(t, _meas(robot, t, f, theta, thd), f_ref, events)
    assert be.off == [] and len(events) == 0 and watch.lost_count == 0
