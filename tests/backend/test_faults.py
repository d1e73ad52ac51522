"""The fault drills' parts: ``--inject`` parsing, the one injection scheduler of both backends (order, times,
one shot, period boundaries) and the fault record."""

import pytest

from msk.backend.faults import BOUNDARY, Fault, Injection, InjectionSchedule, validate_injection
from msk.core.errors import FaultError, InputError


def test_due_pops_in_time_order_once_each():
    late, early, mid = Injection("sensor-nan", 0.30, "m1"), Injection("heartbeat-loss", 0.10), \
        Injection("ecu-silent", 0.20, "2")
    s = InjectionSchedule([late, early, mid])
    assert s.pending == (early, mid, late) and len(s) == 3
    assert s.due(0.05) == []
    assert s.due(0.25) == [early, mid]          # both due in this period, earliest first
    assert s.due(0.25) == []                    # one shot: never again
    assert s.due(10.0) == [late]
    assert s.due(10.0) == [] and len(s) == 0


def test_equal_times_keep_the_order_given_and_added_ones_slot_in():
    a, b = Injection("heartbeat-loss", 0.5), Injection("bus-garbage", 0.5)
    s = InjectionSchedule([a, b])
    c = Injection("sensor-nan", 0.2, "m3")
    s.add(c)
    d = Injection("ecu-silent", 0.5, "1")
    s.add(d)
    assert s.pending == (c, a, b, d)
    assert s.due(0.6) == [c, a, b, d]


@pytest.mark.parametrize("t_end, fires", [
    (0.30000000000000004, False),   # a clock summing 60 host periods of 5 ms ends here: T = 0.3 is on the boundary
    (0.3, False),                   # a clock counting ECU ticks: the same boundary
    (0.3 + 2 * BOUNDARY, True),     # the period really contains T
    (0.2999, False),
])
def test_an_injection_on_a_period_boundary_belongs_to_the_period_that_starts_there(t_end, fires):
    s = InjectionSchedule([Injection("sensor-nan", 0.3, "m1")])
    assert bool(s.due(t_end)) is fires
    if not fires:  # the next period, which starts at T, fires it
        assert len(s.due(t_end + 5e-3)) == 1


def test_parse_and_bad_specs():
    assert Injection.parse("ecu-silent:3@1.5") == Injection("ecu-silent", 1.5, "3")
    assert Injection.parse("heartbeat-loss@2") == Injection("heartbeat-loss", 2.0, None)
    for bad, what in [("heartbeat-loss", "KIND"), ("meteor@1", "unknown fault kind"),
                      ("sensor-nan@1", "needs an argument"), ("bus-garbage@soon", "not a time")]:
        with pytest.raises(InputError, match=what):
            Injection.parse(bad)


def test_the_tendon_drills_parse():
    r = Injection.parse("rupture:biceps@12")
    assert r == Injection("rupture", 12.0, "biceps") and r.muscle == "biceps" and r.slip_m == 0.0
    s = Injection.parse("slip:triceps:10@8")
    assert s == Injection("slip", 8.0, "triceps:10") and s.muscle == "triceps"
    assert s.slip_m == pytest.approx(0.010)
    assert Injection.parse("slip:triceps:-2.5@1").slip_m == pytest.approx(-0.0025)
    assert Injection.parse("sensor-nan:m1@1").muscle == "m1" and Injection.parse("ecu-silent:3@1").muscle is None
    for bad in ("rupture@3", "slip:triceps@8", "slip:triceps:x@8", "slip:triceps:0@8", "slip::3@8",
                "slip:triceps:500@8", "slip:triceps:nan@8"):
        with pytest.raises(InputError, match="needs"):
            Injection.parse(bad)


def test_validate_names_the_tendon_drills_muscle(sphere5):
    for spec in ("rupture:biceps@1", "slip:biceps:3@1"):
        with pytest.raises(InputError, match="unknown muscle; muscles: m1"):
            validate_injection(sphere5, Injection.parse(spec), "sim")
    validate_injection(sphere5, Injection.parse("slip:m2:3@1"), "can")
    validate_injection(sphere5, Injection.parse("rupture:m2@1"), "sim")


def test_validate_names_the_nodes_and_muscles(sphere5):
    with pytest.raises(InputError, match="no ECU node '9'"):
        validate_injection(sphere5, Injection.parse("ecu-silent:9@1"), "sim")
    with pytest.raises(InputError, match="unknown muscle; muscles: m1"):
        validate_injection(sphere5, Injection.parse("sensor-nan:biceps@1"), "can")
    with pytest.raises(InputError, match="the simulator has no bus"):
        validate_injection(sphere5, Injection.parse("bus-garbage@1"), "sim")
    validate_injection(sphere5, Injection.parse("bus-garbage@1"), "can")


def test_the_fault_record_comes_from_the_error_and_counts_from_the_run_start():
    e = FaultError("heartbeat-loss", "fault at t = 0.710 s: ...", t=10.71, source="node 1", t_motors_off=10.695)
    f = Fault.from_error(e)
    assert f == Fault("heartbeat-loss", "node 1", 10.71, 10.695, "fault at t = 0.710 s: ...")
    g = f.since(10.0)
    assert g.t_detected == pytest.approx(0.71) and g.t_motors_off == pytest.approx(0.695)
    assert list(g.to_dict()) == ["kind", "source", "t_detected", "t_motors_off", "message"]
    # without its own motors-off time a fault switched the motors off when it was detected; no time: none
    assert Fault.from_error(FaultError("bound-exceeded", "x", t=2.0)).t_motors_off == 2.0
    h = Fault.from_error(FaultError("sensor-nan", "observer", source="observer")).since(1.0)
    assert h.t_detected is None and h.t_motors_off is None
