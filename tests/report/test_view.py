"""msk.report.view and msk.report.view_scene: the pages hold no network address, their numbers are msk's
kinematics, the replay frames and the slider poses are the ones documented.  (The pages in a real browser:
tests/report/test_view_browser.py.)"""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from msk.core.errors import InputError
from msk.io.runlog import read_run_log
from msk.model import quaternion as quat
from msk.model.path import MusclePaths
from msk.model.workspace import swing_twist
from msk.report.view import (
    DEFAULT_FPS,
    MAX_DEFAULT_FRAMES,
    _viewer_js,
    frame_rows,
    network_addresses,
    robot_page,
    run_events,
    run_page,
)
from msk.report.view_scene import build_scene, compute_poses, slider_dofs, slider_poses
from tests.run_synth import make_run_log


def page_data(html: str) -> dict:
    m = re.search(r'<script type="application/json" id="msk-data">(.*?)</script>', html, re.S)
    assert m, "no msk-data block"
    return json.loads(m.group(1).replace("<\\/", "</"))


def decode(spec: dict) -> np.ndarray:
    dtype = {"f4": np.float32, "f8": np.float64, "i2": np.int16}[spec["dtype"]]
    return np.frombuffer(base64.b64decode(spec["b64"]), dtype=dtype)


def test_network_addresses_finds_every_scheme():
    assert network_addresses("see https://a.b/c and ws://x:1 or file:///tmp") == ["file://", "https://", "ws://"]
    assert network_addresses("a data: uri, wss: alone, 12:30 // comment") == []


def test_the_viewer_bundle_is_meshcat_made_offline():
    js, notice = _viewer_js()
    assert "MeshCat" in js and len(js) > 500_000
    assert network_addresses(js) == []
    assert "document.documentElement.namespaceURI" in js and "</script" not in js
    assert "three" in notice.lower() and "MIT" in notice


def test_robot_page_paths_are_msks_paths_at_every_slider_pose(anthrob):
    page = robot_page(anthrob, budget=60)
    assert network_addresses(page.html) == []
    d = page_data(page.html)
    dofs, mode = slider_dofs(anthrob, 60)
    alphas = slider_poses(anthrob, dofs, mode)
    assert d["n_frames"] == len(alphas) == page.frames
    assert [x["label"] for x in d["dofs"]] == [x.label for x in dofs]
    paths = decode(d["paths"]).reshape(d["n_frames"], d["n_points"], 3) * d["path_step"] + d["path_offset"]
    mp = MusclePaths(anthrob)
    scene = build_scene(anthrob)
    for k in (0, len(alphas) // 2, len(alphas) - 1):
        off = 0
        for poly, n in zip(mp.all_path_points(alphas[k], scene.n_arc), scene.muscle_points, strict=True):
            ours = paths[k, off:off + n]
            assert np.allclose(ours[0], poly[0], atol=2 * d["path_step"])       # origin anchor
            assert np.allclose(ours[-1], poly[-1], atol=2 * d["path_step"])     # insertion anchor
            if len(poly) == n:                                                  # wrapped: the arc itself
                assert np.allclose(ours, poly, atol=2 * d["path_step"])
            off += n
    # the joint frames are Pinocchio's forward kinematics
    pos = decode(d["position"]).reshape(d["n_frames"], d["n_joints"], 3)
    data = anthrob.model.createData()
    pin.forwardKinematics(anthrob.model, data, alphas[-1])
    assert np.allclose(pos[-1], [data.oMi[j].translation for j in range(d["n_joints"])], atol=1e-6)


def test_slider_poses_follow_the_workspace_definition(anthrob, hopper2):
    for robot in (anthrob, hopper2):
        dofs, mode = slider_dofs(robot)
        assert mode == "grid" and np.prod([len(x.values) for x in dofs]) <= 4096
        alphas = slider_poses(robot, dofs, mode)
        # the neutral slider values give the neutral pose
        strides = np.cumprod([1] + [len(x.values) for x in dofs[::-1]])[:-1][::-1]
        k0 = int(sum(x.neutral * s for x, s in zip(dofs, strides, strict=True)))
        assert np.allclose(alphas[k0], robot.skeleton.neutral())
        # a spherical joint's sliders are its swing vector (perpendicular to the range axis) and its twist
        j = next(j for j in robot.skeleton.joints if j.is_spherical)
        rng = robot.ranges[j.name]
        k = int(sum((len(x.values) - 1) * s for x, s in zip(dofs, strides, strict=True)))  # every slider at max
        q = quat.to_thesis(alphas[k][j.idx_q:j.idx_q + 4])
        swing, twist = swing_twist(q, np.array(rng.axis))
        assert twist == pytest.approx(rng.twist_upper, abs=1e-9)
        assert np.linalg.norm(swing) == pytest.approx(np.sqrt(2) * rng.cone, abs=1e-9)


def test_many_sliders_fall_back_to_one_line_per_slider(anthrob):
    dofs, mode = slider_dofs(anthrob, budget=20)
    assert mode == "lines"
    alphas = slider_poses(anthrob, dofs, mode)
    assert len(alphas) == 1 + sum(len(x.values) for x in dofs)
    assert np.allclose(alphas[0], anthrob.skeleton.neutral())


def test_frame_rows():
    t = np.arange(0, 60, 0.005)
    rows, k = frame_rows(t, None, None)
    assert k == round(1 / (DEFAULT_FPS * 0.005)) and rows[0] == 0 and rows[-1] == len(t) - 1
    assert np.all(np.diff(rows[:-1]) == k)
    assert frame_rows(t, None, 3)[1] == 3
    assert frame_rows(t, 10.0, None)[1] == 20
    long = np.arange(0, 3600, 0.005)
    rows, k = frame_rows(long, None, None)
    assert len(rows) <= MAX_DEFAULT_FRAMES + 1
    assert len(frame_rows(long, 25.0, None)[0]) > MAX_DEFAULT_FRAMES  # an explicit --fps is honoured
    for fps, dec in ((10.0, 2), (0.0, None), (float("nan"), None), (None, 0)):
        with pytest.raises(InputError):
            frame_rows(t, fps, dec)


def test_run_page_ghost_forces_and_events(anthrob, tmp_path: Path):
    fault = {"kind": "sensor-nan", "source": "guard", "t_detected": 1.2, "t_motors_off": 1.25,
             "message": "force sensor reads NaN"}
    p = make_run_log(tmp_path / "run.parquet", robot="anthrob", n=200,
                     metadata={"msk.injections": json.dumps(["heartbeat-loss@0.7"]), "msk.fault": json.dumps(fault),
                               "msk.exit_reason": "fault"})
    log = read_run_log(p)
    page = run_page(log, anthrob)
    assert network_addresses(page.html) == []
    d = page_data(page.html)
    n = d["n_frames"]
    times = decode(d["times"])
    t = log.frame["t"].to_numpy()
    rows = np.searchsorted(t, times)
    assert np.allclose(t[rows], times)
    forces = decode(d["forces"]).reshape(n, len(anthrob.muscles))
    assert np.allclose(forces, log.frame[[f"force.{m}" for m in anthrob.muscle_names]].to_numpy()[rows], atol=1e-4)
    assert d["force_range"][0] <= forces.min() and d["force_range"][1] >= forces.max()
    # the ghost is the reference pose
    from msk.io.session import columns_to_alpha, q_columns

    ref = columns_to_alpha(anthrob, log.frame[q_columns(anthrob, "q_ref")].to_numpy()[rows[-1]])
    ghost = compute_poses(build_scene(anthrob), ref[None], paths=False)
    gq = decode(d["ghost"]["quaternion"]).reshape(n, d["n_joints"], 4)
    assert np.allclose(gq[-1], ghost.quaternion[0], atol=1e-6)
    kinds = [(e["kind"], e["label"]) for e in run_events(log)]
    assert ("inject", "injected heartbeat-loss@0.7") in kinds
    assert any(k == "fault" and "fault detected" in lab for k, lab in kinds)
    assert any(k == "rep" for k, _ in kinds) and any(k == "warn" and "QP fallback" in lab for k, lab in kinds)
    assert d["events"] == run_events(log)


def test_run_page_refuses_a_log_of_another_robot(sphere5, anthrob, tmp_path: Path):
    from msk.core.errors import DataFileError

    log = read_run_log(make_run_log(tmp_path / "run.parquet", robot="sphere5", n=20))
    with pytest.raises(DataFileError, match="--robot"):
        run_page(log, anthrob)
