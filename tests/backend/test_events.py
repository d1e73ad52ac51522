"""msk.backend.events: the Event record, the run's EventLog (injection times matched to detections, no
duplicates), the JSON round trip."""

from __future__ import annotations

import json

import pytest

from msk.backend.events import Event, EventLog, events_from_list, injection_muscle, shifted
from msk.backend.faults import Injection
from msk.core.errors import InputError


def test_an_event_checks_its_kind_and_action_and_round_trips():
    ev = Event("rupture", "biceps", 12.0, 12.01, "degraded")
    assert ev.latency == pytest.approx(0.01)
    d = json.loads(json.dumps(ev.to_dict()))
    assert d == {"kind": "rupture", "muscle": "biceps", "t": 12.0, "t_detected": 12.01, "action": "degraded"}
    assert Event.from_dict(d) == ev
    assert Event("slip", "triceps", None, 3.0, "relearned").latency is None
    with pytest.raises(ValueError, match="kind 'snap'"):
        Event("snap", "biceps", None, 1.0, "degraded")
    with pytest.raises(ValueError, match="action 'ignored'"):
        Event("slip", "biceps", None, 1.0, "ignored")


def test_the_muscle_an_injection_names():
    assert injection_muscle(Injection("rupture", 1.0, "biceps")) == "biceps"
    assert injection_muscle(Injection("slip", 1.0, "triceps:10")) == "triceps"
    assert injection_muscle(Injection("heartbeat-loss", 1.0)) is None
    assert injection_muscle(Injection("ecu-silent", 1.0, "3")) is None


def test_a_detection_gets_the_time_of_its_injection():
    # two slips of one muscle and a rupture of another; robot time starts at 0.5 s
    inj = [Injection("slip", 2.5, "triceps:10"), Injection("slip", 6.5, "triceps:5"),
           Injection("rupture", 4.5, "biceps"), Injection("heartbeat-loss", 1.0)]
    log = EventLog(shifted(inj, 0.5))
    a = log.add("slip", "triceps", 2.03, "relearned")
    b = log.add("rupture", "biceps", 4.012, "degraded")
    c = log.add("slip", "triceps", 6.1, "degraded")
    assert (a.t, b.t, c.t) == (2.0, 4.0, 6.0)
    # the same rupture reported again: nothing new (a tendon ruptures once)
    assert log.add("rupture", "biceps", 4.02, "degraded") is None
    # a slip nobody injected (both injections claimed): a real event, t None
    d = log.add("slip", "triceps", 9.0, "degraded")
    assert d is not None and d.t is None
    assert [e["t"] for e in log.to_list()] == [2.0, 4.0, 6.0, None] and len(log) == 4
    assert log.has("rupture", "biceps") and not log.has("rupture", "triceps")


def test_a_detection_before_its_injection_is_not_explained_by_it():
    log = EventLog([Injection("rupture", 5.0, "biceps")])
    ev = log.add("slip", "biceps", 4.0, "degraded")
    assert ev.t is None
    later = log.add("slip", "biceps", 5.01, "degraded")
    assert later is not None and later.t is None  # the injection is of a rupture, not a slip
    rup = log.add("rupture", "biceps", 4.9, "stopped")
    assert rup.t is None  # before the injection at 5.0


def test_set_action_replaces_it():
    log = EventLog()
    ev = log.add("slip", "biceps", 1.0, "degraded")
    new = log.set_action(ev, "relearned")
    assert log.events == (new,) and new.action == "relearned" and new.t_detected == 1.0


def test_events_from_list_names_the_bad_entry():
    assert events_from_list([{"kind": "slip", "muscle": "m", "t": None, "t_detected": 1, "action": "degraded"}])
    with pytest.raises(InputError, match=r"events\[0\]: .*missing 'action'"):
        events_from_list([{"kind": "slip", "muscle": "m", "t": None, "t_detected": 1}])
    with pytest.raises(InputError, match="must be a JSON list"):
        events_from_list({"kind": "slip"})
