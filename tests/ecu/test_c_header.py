"""msk.ecu.c_header: the per-muscle gains as a C header for the ECU firmware."""

from __future__ import annotations

import dataclasses

from msk.control.gains import default_gains
from msk.ecu.c_header import c_header, write_c_header


def test_header_has_every_muscle_in_robot_order(tmp_path, sphere5):
    g = default_gains(sphere5)
    text = write_c_header(tmp_path / "g.h", g, sphere5).read_text()
    assert text == c_header(g, sphere5)
    assert "#define MSK_NUM_MUSCLES 5" in text and "#define MSK_ECU_PERIOD 0.001f" in text
    assert "schema gains/1" in text
    rows = [ln for ln in text.splitlines() if ln.startswith('    {"')]
    assert [r.split('"')[1] for r in rows] == sphere5.muscle_names


def test_names_are_escaped_as_c_strings(sphere5):
    g = default_gains(sphere5)
    odd = dataclasses.replace(g.muscles[0], name='a"b\\c')
    text = c_header(dataclasses.replace(g, muscles=(odd,)), _Renamed(sphere5, 'a"b\\c'))
    assert '{"a\\"b\\\\c", ' in text


class _Renamed:
    """sphere5 with its first muscle answering to another name (c_header only asks robot.muscle)."""

    def __init__(self, robot, name):
        self._robot, self._name = robot, name

    def muscle(self, name):
        return self._robot.muscle(self._robot.muscle_names[0] if name == self._name else name)
