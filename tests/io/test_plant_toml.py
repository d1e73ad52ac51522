"""Plant-deviation files (msk/io/plant_toml.py): the schema, strictness, and distributions drawn from seed."""

from __future__ import annotations

import pytest

from msk.core.errors import InputError
from msk.io.plant_toml import (
    MUSCLE_KEYS,
    SECTIONS,
    Dist,
    load_plant,
    neutral_table,
    parse_plant,
    resolve_plant_path,
)
from msk.model.robot import shipped_robots_dir


def test_every_key_parses_and_defaults_are_neutral():
    dev = parse_plant({})
    assert dev.is_neutral and dev.seed == 0
    full = parse_plant(neutral_table())
    assert full.is_neutral
    assert {k for (s, k) in full.values if s == "muscles"} == set(MUSCLE_KEYS)
    for sec, keys in SECTIONS.items():
        for k, v in keys.items():
            assert full.value(sec, k) == v


def test_values_distributions_and_muscle_overrides():
    dev = parse_plant({"seed": 3, "skeleton": {"mass_scale": 1.2},
                       "muscles": {"stiffness_scale": {"normal": [1.0, 0.1]}, "tendon_friction": 0.2,
                                   "m1": {"tendon_friction": 0.3, "length_offset": {"uniform": [0, 0.002]}}}})
    assert dev.seed == 3 and not dev.is_neutral
    assert dev.value("skeleton", "mass_scale") == 1.2
    assert dev.value("muscles", "stiffness_scale") == Dist("normal", 1.0, 0.1)
    assert dev.muscle_value("m1", "tendon_friction") == 0.3
    assert dev.muscle_value("m2", "tendon_friction") == 0.2
    assert dev.muscle_value("m1", "length_offset") == Dist("uniform", 0.0, 0.002)


@pytest.mark.parametrize("raw, needle", [
    ({"sead": 1}, "unknown key(s) sead"),
    ({"skeleton": {"mass": 1.2}}, "[skeleton]: unknown key(s) mass"),
    ({"muscles": {"stiffnes_scale": 1.0}}, "unknown key stiffnes_scale"),
    ({"muscles": {"m1": {"spring": 2}}}, "[muscles.m1]: unknown key(s) spring"),
    ({"sensors": {"joint_offset": -0.1}}, "sensors.joint_offset: must be at least 0"),
    ({"skeleton": {"mass_scale": 0.0}}, "skeleton.mass_scale: must be positive"),
    ({"muscles": {"tendon_friction": 1.0}}, "muscles.tendon_friction: must be in [0, 1)"),
    ({"skeleton": {"mass_scale": "big"}}, "expected a number or a distribution"),
    ({"skeleton": {"mass_scale": {"gauss": [1, 2]}}}, "a distribution is"),
    ({"skeleton": {"mass_scale": {"normal": [1, -2]}}}, "std must not be negative"),
    ({"skeleton": {"mass_scale": {"uniform": [2, 1]}}}, "lo <= hi"),
    ({"seed": -1}, "seed: expected a non-negative integer"),
])
def test_bad_entries_name_the_key(raw, needle):
    with pytest.raises(InputError) as e:
        parse_plant(raw, "f.toml")
    assert needle in e.value.message and e.value.message.startswith("f.toml: ")


def test_distributions_are_drawn_reproducibly_from_the_seed():
    import numpy as np

    d = Dist("normal", 1.0, 0.1)
    a = [d.draw(np.random.default_rng([5, 1, i])) for i in range(4)]
    b = [d.draw(np.random.default_rng([5, 1, i])) for i in range(4)]
    c = [d.draw(np.random.default_rng([6, 1, i])) for i in range(4)]
    assert a == b and a != c and len(set(a)) == 4
    u = Dist("uniform", 2.0, 3.0)
    assert all(2.0 <= u.draw(np.random.default_rng([0, i])) <= 3.0 for i in range(20))


def test_names_resolve_under_the_robots_plants_directory(tmp_path):
    robot_dir = shipped_robots_dir() / "anthrob"
    p = resolve_plant_path("real", robot_dir)
    assert p == robot_dir / "plants" / "real.toml"
    dev = load_plant(p)
    assert not dev.is_neutral
    f = tmp_path / "f.toml"
    f.write_text("seed = 1\n[friction]\njoint_scale = 2.0\n")
    assert resolve_plant_path(str(f), robot_dir) == f.resolve()
    with pytest.raises(InputError, match="named plants: random, real"):
        resolve_plant_path("nope", robot_dir)
    bad = tmp_path / "bad.toml"
    bad.write_text("seed = \n")
    with pytest.raises(InputError, match="not valid TOML"):
        load_plant(bad)
