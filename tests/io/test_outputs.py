"""The output rules: no output over an input, no two outputs on one file, --overwrite, fresh names."""

from __future__ import annotations

import pytest

from msk.core.errors import InputError
from msk.io.outputs import check_outputs, fresh_name, robot_inputs
from msk.io.parquet import ParquetLog, journal_path


def test_an_output_over_an_input_file_or_into_an_input_directory(tmp_path):
    a = tmp_path / "a.toml"
    a.write_text("x")
    with pytest.raises(InputError, match=r"-o .*a\.toml is an input of this command \(--gains .*a\.toml\)"):
        check_outputs([("-o", a)], [("--gains", a)])
    (tmp_path / "sub").mkdir()
    with pytest.raises(InputError, match="the same"):  # another spelling of the same file
        check_outputs([("-o", tmp_path / "sub" / ".." / "a.toml"), ("--plot", a)])
    model = tmp_path / "model"
    model.mkdir()
    with pytest.raises(InputError, match="inside an input directory .*--jacobian"):
        check_outputs([("-o", model / "new.parquet")], [("--jacobian", model)])
    link = tmp_path / "link.toml"
    link.symlink_to(a)
    with pytest.raises(InputError, match="is an input"):
        check_outputs([("-o", link)], [("--control", a)])
    check_outputs([("-o", tmp_path / "b.toml"), ("--emit-c", None)], [("--gains", a), ("--control", None)])


def test_two_outputs_on_one_file(tmp_path):
    with pytest.raises(InputError, match="-o .*same.out and --emit-c .*same.out name the same file"):
        check_outputs([("-o", tmp_path / "same.out"), ("--emit-c", tmp_path / "same.out")])


def test_an_existing_recording_needs_overwrite(tmp_path):
    out = tmp_path / "s.parquet"
    out.write_bytes(b"old")
    check_outputs([("-o", out)])  # not a recording: an existing file may be replaced
    with pytest.raises(InputError, match="exists; give --overwrite"):
        check_outputs([("-o", out)], recordings=["-o"])
    check_outputs([("-o", out)], overwrite=True, recordings=["-o"])


def test_a_journal_with_rows_blocks_even_with_overwrite(tmp_path):
    out = tmp_path / "s.parquet"
    log = ParquetLog(out, ["t"], {})
    for k in range(200):
        log.append([k * 0.005])
    log._fh.close()
    log._closed = True
    with pytest.raises(InputError, match="msk recover"):
        check_outputs([("-o", out)], overwrite=True, recordings=["-o"])


def test_fresh_name_skips_files_and_journals(tmp_path):
    p = tmp_path / "msk-run-anthrob-dsc.parquet"
    assert fresh_name(p) == p
    p.write_bytes(b"")
    assert fresh_name(p) == tmp_path / "msk-run-anthrob-dsc-2.parquet"
    journal_path(tmp_path / "msk-run-anthrob-dsc-2.parquet").write_bytes(b"")
    assert fresh_name(p) == tmp_path / "msk-run-anthrob-dsc-3.parquet"


def test_robot_inputs_name_the_description_files(sphere5):
    names = {p.name for _, p in robot_inputs(sphere5)}
    assert {"robot.toml", "control.toml", "sphere5.xml", "trajectories", "gains.toml", "model"} <= names
    assert "gains.toml" not in {p.name for _, p in robot_inputs(sphere5, everything=False)}
