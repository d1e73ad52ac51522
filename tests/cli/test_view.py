"""``msk view``, ``msk robot show --view`` and the views of ``msk report -o``: what is written, what is refused."""

from __future__ import annotations

import json
from pathlib import Path

from msk.report.view import network_addresses
from tests.conftest import HOPPER2
from tests.fit_synth import write_synthetic_session
from tests.run_synth import make_run_log


def test_view_a_run_writes_one_offline_page(run_msk, tmp_path: Path):
    log = make_run_log(tmp_path / "run.parquet", robot="sphere5", n=100)
    out = tmp_path / "v.html"
    code, stdout, stderr = run_msk("view", str(log), "-o", str(out), columns="200")
    assert code == 0, stderr
    assert "run view of sphere5" in stdout and "frames" in stdout
    text = out.read_text(encoding="utf-8")
    assert network_addresses(text) == [] and "<script src" not in text
    # never replaces a file without --overwrite
    before = out.stat().st_mtime_ns
    code, _, stderr = run_msk("view", str(log), "-o", str(out))
    assert code == 2 and "--overwrite" in stderr and out.stat().st_mtime_ns == before
    code, stdout, stderr = run_msk("view", str(log), "-o", str(out), "--overwrite", "--decimate", "5", "--json")
    assert code == 0, stderr
    doc = json.loads(stdout)
    assert doc["kind"] == "run" and doc["decimate"] == 5 and doc["frames"] == 41 and doc["bytes"] > 0


def test_view_a_session_and_a_robot(run_msk, sphere5, tmp_path: Path):
    session = tmp_path / "s.parquet"
    write_synthetic_session(session, sphere5, duration=10.0)
    code, stdout, stderr = run_msk("view", str(session), "-o", str(tmp_path / "s.html"), "--fps", "5", "--json")
    assert code == 0, stderr
    assert json.loads(stdout)["kind"] == "session" and json.loads(stdout)["frames"] == 51
    code, stdout, stderr = run_msk("view", "sphere5", "-o", str(tmp_path / "r.html"), "--json")
    assert code == 0, stderr
    assert json.loads(stdout)["kind"] == "robot"


def test_view_an_unshipped_robots_run_needs_its_robot(run_msk, tmp_path: Path):
    log = make_run_log(tmp_path / "run.parquet", robot=str(HOPPER2 / "robot.toml"), n=50)
    code, _, stderr = run_msk("view", str(log), "-o", str(tmp_path / "v.html"))
    assert code == 2 and "hopper2" in stderr and "--robot" in stderr and "Traceback" not in stderr
    code, _, stderr = run_msk("view", str(log), "--robot", str(HOPPER2 / "robot.toml"), "-o", str(tmp_path / "v.html"))
    assert code == 0, stderr


def test_bad_input_is_one_message_exit_2(run_msk, tmp_path: Path):
    log = make_run_log(tmp_path / "run.parquet", robot="sphere5", n=50)
    notes = tmp_path / "notes.txt"
    notes.write_text("hello")
    cases = [
        (["view", "no-such-robot", "-o", str(tmp_path / "a.html")], "unknown robot"),
        (["view", str(log), "--fps", "5", "--decimate", "2", "-o", str(tmp_path / "b.html")], "not both"),
        (["view", str(log), "--fps", "-1", "-o", str(tmp_path / "c.html")], "--fps"),
        (["view", "sphere5", "--fps", "5", "-o", str(tmp_path / "d.html")], "joint sliders"),
        (["view", str(log), "-o", str(log)], "input"),
        (["view", str(notes), "-o", str(tmp_path / "e.html")], "notes.txt"),
        (["view", str(log), "--robot", "anthrob", "-o", str(tmp_path / "f.html")], "sphere5"),
    ]
    for args, needle in cases:
        code, _, stderr = run_msk(*args, columns="300")
        assert code == 2, (args, stderr)
        assert needle in stderr and "Traceback" not in stderr, (args, stderr)
    assert not any(tmp_path.glob("*.html"))


def test_robot_show_view(run_msk, tmp_path: Path, monkeypatch):
    out = tmp_path / "robot.html"
    code, stdout, stderr = run_msk("robot", "show", str(HOPPER2 / "robot.toml"), "--view", "-o", str(out),
                                   columns="200")
    assert code == 0, stderr
    assert "wrote" in stdout and out.is_file() and network_addresses(out.read_text(encoding="utf-8")) == []
    code, _, stderr = run_msk("robot", "show", "sphere5", "-o", str(tmp_path / "x.html"))
    assert code == 2 and "--view" in stderr
    # without -o: a fresh name in the working directory, never replacing a file
    monkeypatch.chdir(tmp_path)
    (tmp_path / "msk-view-sphere5.html").write_text("keep")
    code, stdout, stderr = run_msk("robot", "show", "sphere5", "--view", "--json")
    assert code == 0, stderr
    assert json.loads(stdout)["view"] == "msk-view-sphere5-2.html"
    assert (tmp_path / "msk-view-sphere5.html").read_text() == "keep"


def test_report_links_each_runs_view(run_msk, tmp_path: Path):
    a = make_run_log(tmp_path / "a.parquet", robot="sphere5", controller="dsc", n=60)
    b = make_run_log(tmp_path / "b.parquet", robot="sphere5", controller="cfc", n=60)
    out = tmp_path / "rep"
    code, stdout, stderr = run_msk("report", str(a), str(b), "-o", str(out), columns="200")
    assert code == 0, stderr
    html = (out / "report.html").read_text(encoding="utf-8")
    for label in ("dsc", "cfc"):
        assert f'<a href="view-{label}.html">3-D view</a>' in html
        assert network_addresses((out / f"view-{label}.html").read_text(encoding="utf-8")) == []
    assert "2 3-D view(s)" in stdout
    out2 = tmp_path / "rep2"
    code, _, stderr = run_msk("report", str(a), "-o", str(out2), "--no-views")
    assert code == 0, stderr
    assert not list(out2.glob("view-*.html")) and "3-D view" not in (out2 / "report.html").read_text()


def test_report_notes_a_run_without_a_view(run_msk, tmp_path: Path):
    log = make_run_log(tmp_path / "h.parquet", robot=str(HOPPER2 / "robot.toml"), n=40)
    out = tmp_path / "rep"
    code, _, stderr = run_msk("report", str(log), "-o", str(out))
    assert code == 0, stderr
    assert not list(out.glob("view-*.html"))
    assert "no 3-D view" in (out / "report.html").read_text(encoding="utf-8")
