"""Bus load with real frame overhead, against the thesis' Eq. 3.1."""

from __future__ import annotations

import json

import pytest

from msk.core.errors import InputError
from msk.deploy.busload import WARN_LOAD, bus_load, eq31
from msk.deploy.protocol import frame_bits


def test_eq31_for_50_muscles_is_680_kbit():
    assert eq31(50, 200.0) == pytest.approx(680e3)


def test_anthrob_traffic_counts_every_frame(anthrob):
    d = bus_load(anthrob, 200.0)
    rows = {r["message"]: r for r in d["rows"]}
    m = len(anthrob.muscles)
    assert rows["MuscleCommand"]["frames_per_s"] == rows["MuscleSensor"]["frames_per_s"] == 200 * m
    assert rows["HeartBeat"]["frames_per_s"] == 200
    assert rows["JointQuat"]["frames_per_s"] == rows["JointAngle"]["frames_per_s"] == 200  # shoulder, elbow
    assert d["bit_per_s_worst"] == pytest.approx(sum(r["frames_per_s"] * r["bits_worst"] for r in d["rows"]))
    assert rows["MuscleSensor"]["bits_worst"] == frame_bits(8)
    # framing costs: the real traffic is several times the payload-only estimate
    assert d["bit_per_s_worst"] > d["bit_per_s_nominal"] > 2 * d["eq31_bit_per_s"]
    assert d["load_worst"] == pytest.approx(d["bit_per_s_worst"] / 1e6)


def test_load_scales_with_rate_and_warns(anthrob):
    low, high = bus_load(anthrob, 100.0), bus_load(anthrob, 400.0)
    assert high["bit_per_s_worst"] == pytest.approx(4 * low["bit_per_s_worst"])
    assert not low["warn"] and high["warn"] and high["load_worst"] > WARN_LOAD
    fifty = bus_load(anthrob, 200.0, muscles=50)
    assert fifty["warn"] and fifty["eq31_bit_per_s"] == pytest.approx(680e3)


@pytest.mark.parametrize("kwargs", [{"rate": 0.0}, {"bitrate": -1.0}, {"muscles": 0}])
def test_bad_arguments(anthrob, kwargs):
    with pytest.raises(InputError):
        bus_load(anthrob, **{"rate": 200.0, **kwargs})


def test_cli(run_msk):
    code, out, err = run_msk("deploy", "bus-load", "--robot", "sphere5", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["muscles"] == 5 and d["controller"] == "dsc"
    code, out, err = run_msk("deploy", "bus-load", "--robot", "anthrob", "--muscles", "50")
    assert code == 0 and "Eq. 3.1" in out and "680 kbit/s" in out and "exceeds 70 %" in err
    code, _, err = run_msk("deploy", "bus-load", "--rate", "-5")
    assert code == 2 and "--rate" in err
    code, _, err = run_msk("deploy", "bus-load", "-c", "pid")
    assert code == 2 and "unknown controller" in err


def test_cli_dbc(run_msk, tmp_path):
    import cantools

    code, _, err = run_msk("deploy", "dbc", "--robot", "sphere5", "-o", str(tmp_path / "s.dbc"))
    assert code == 0, err
    db = cantools.database.load_file(str(tmp_path / "s.dbc"))
    assert "MuscleSensor_m1" in {m.name for m in db.messages}
