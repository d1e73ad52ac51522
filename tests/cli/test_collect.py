"""msk collect --plant: the simulated plant is perturbed and the session records the drawn plant."""

from __future__ import annotations

import json

import pyarrow.parquet as pq


def test_collect_with_a_plant_file(tmp_path, run_msk):
    plant = tmp_path / "c.toml"
    plant.write_text("seed = 1\n[skeleton]\nmass_scale = 1.1\n[muscles]\ntendon_friction = 0.1\n")
    out = tmp_path / "s.parquet"
    code, stdout, stderr = run_msk("collect", "-r", "sphere5", "--duration", "2", "--plant", str(plant),
                                   "-o", str(out), "--json")
    assert code == 0, stderr
    d = json.loads(stdout)
    assert d["plant"]["links"]["ball"]["mass_scale"] == 1.1
    assert all(m["tendon_friction"] == 0.1 for m in d["plant"]["muscles"].values())
    md = pq.read_metadata(out).metadata
    assert json.loads(md[b"msk.plant.deviation"]) == d["plant"]
    code, _, stderr = run_msk("collect", "-r", "sphere5", "--duration", "2", "--plant", "real",
                              "-o", str(tmp_path / "s2.parquet"))
    assert code == 2 and "named plants: none" in stderr
