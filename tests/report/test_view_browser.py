"""msk view's pages in a real headless Chromium (playwright drives the OS package's browser; WebGL through its
software renderer, SwiftShader).

For a run log (the shipped Anthrob, with wrap obstacles), a session (sphere5), a shipped robot (sphere5) and
an unshipped one (tests/data/hopper2), each page opened from ``file://``:

* no error reaches the console;
* the canvas is not blank: the robot is drawn (hiding msk's objects changes the picture);
* two different ``#t=`` give different pictures;
* the picture shows the robot where msk's kinematics put it: each muscle's origin anchor and each joint origin,
  computed by msk (:class:`msk.model.path.MusclePaths`, Pinocchio) and projected with the page's own camera
  matrices, lands on pixels that change when the muscles (joints) are hidden.

Without Chromium or playwright these tests skip with a message, except in CI (``CI`` set), where they fail.
"""

from __future__ import annotations

import base64
import io
import os
import shutil
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from msk.app.view import build_view, open_target
from msk.io.runlog import read_run_log
from msk.io.session import columns_to_alpha, q_columns, read_session
from msk.model.path import MusclePaths
from msk.report.view import network_addresses, write_page
from msk.report.view_scene import slider_dofs, slider_poses
from tests.conftest import HOPPER2
from tests.fit_synth import write_synthetic_session
from tests.run_synth import make_run_log

ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
VIEWPORT = {"width": 640, "height": 440}


def _unavailable(why: str) -> None:
    if os.environ.get("CI"):
        pytest.fail(f"{why}: the browser tests of msk view must run in CI (.ci/run installs chromium)")
    pytest.skip(f"{why}: install the OS package chromium (and pip's playwright) to run msk view's browser tests")


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        exe = shutil.which(name)
        if exe:
            return exe
    return "/usr/bin/chromium" if Path("/usr/bin/chromium").is_file() else None


@pytest.fixture(scope="module")
def browser():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _unavailable("playwright is not installed")
    exe = _chromium()
    if exe is None:
        _unavailable("no Chromium found")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, args=ARGS)
        yield b
        b.close()


class Opened:
    """A page of msk view open in the browser, with the console errors it produced."""

    def __init__(self, browser, path: Path, fragment: str = "") -> None:
        self.errors: list[str] = []
        self.page = browser.new_page(viewport=VIEWPORT)
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.goto(path.as_uri() + fragment)
        self.page.wait_for_function("window.mskView && window.mskView.firstFrameMs !== null", timeout=60_000)
        self.settle()

    def settle(self) -> None:
        self.page.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")

    def js(self, expr: str, *args):  # type: ignore[no-untyped-def]
        return self.page.evaluate(expr, *args)

    def show(self, **parts: bool) -> None:
        for part, on in parts.items():
            self.js(f"mskView.show({part!r}, {str(on).lower()})")
        self.settle()

    def capture(self) -> np.ndarray:
        """The WebGL canvas alone (no HTML panels) as (h, w, 3) ints."""
        from PIL import Image

        url = self.js("mskView.viewer.capture_image()")
        img = Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))).convert("RGB")
        return np.asarray(img, dtype=int)

    def pixel(self, point: np.ndarray, shape: tuple[int, ...]) -> tuple[float, float] | None:
        """Where the world point [m] lands in the canvas image, by the page's camera matrices (None if
        outside)."""
        cam = self.js("mskView.camera()")
        proj = np.array(cam["projection"]).reshape(4, 4).T
        view = np.array(cam["view"]).reshape(4, 4).T
        model = np.array(cam["model"]).reshape(4, 4).T
        c = proj @ view @ model @ np.append(point, 1.0)
        if c[3] <= 0:
            return None
        x, y = c[0] / c[3], c[1] / c[3]
        u, v = (x + 1) / 2 * shape[1], (1 - y) / 2 * shape[0]
        return (u, v) if 3 <= u < shape[1] - 3 and 3 <= v < shape[0] - 3 else None

    def close(self) -> None:
        assert self.errors == [], self.errors
        self.page.close()


def changed_at(a: np.ndarray, b: np.ndarray, uv: tuple[float, float], r: int = 2) -> bool:
    u, v = int(round(uv[0])), int(round(uv[1]))
    diff = np.abs(a[v - r:v + r + 1, u - r:u + r + 1] - b[v - r:v + r + 1, u - r:u + r + 1]).sum(axis=2)
    return bool(diff.max() > 40)


def check_drawn_where_msk_says(opened: Opened, robot, alpha: np.ndarray) -> None:
    """Every muscle's origin anchor and every joint origin of ``robot`` at ``alpha``, by msk's kinematics,
    projected with the page's camera: the muscles (joints) are drawn there."""
    anchors = MusclePaths(robot).anchor_points(alpha)
    for i in range(len(robot.muscles)):     # the page's numbers are msk's
        assert np.allclose(opened.js(f"mskView.pathPoint({i}, 0)"), anchors[i, 0], atol=1e-4)
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, robot.skeleton.normalize(alpha))
    joints = [np.array(data.oMi[j].translation) for j in range(1, robot.model.njoints)]
    opened.show(robot=False, ghost=False, cloud=False, muscles=True)
    with_muscles = opened.capture()
    opened.show(muscles=False)
    without = opened.capture()
    opened.show(robot=True)
    with_robot = opened.capture()
    hits = [opened.pixel(p, with_muscles.shape) for p in anchors[:, 0]]
    inside = [uv for uv in hits if uv is not None]
    assert len(inside) >= len(hits) / 2, "most anchors fall outside the picture"
    missed = [uv for uv in inside if not changed_at(with_muscles, without, uv)]
    assert not missed, f"no muscle drawn at msk's anchor pixels {missed}"
    for p in joints:
        uv = opened.pixel(p, with_robot.shape)
        assert uv is not None and changed_at(with_robot, without, uv), f"no joint drawn at {p} (pixel {uv})"
    opened.show(muscles=True, ghost=True, cloud=True)


def not_blank(opened: Opened) -> np.ndarray:
    full = opened.capture()
    assert full.std() > 5 and len(np.unique(full.reshape(-1, 3), axis=0)) > 50
    opened.show(robot=False, muscles=False, ghost=False, cloud=False)
    empty = opened.capture()
    opened.show(robot=True, muscles=True, ghost=True, cloud=True)
    assert (np.abs(full - empty).sum(axis=2) > 40).sum() > 300, "msk's objects draw nothing"
    return full


def differs(a: np.ndarray, b: np.ndarray) -> bool:
    return bool((np.abs(a - b).sum(axis=2) > 40).sum() > 200)


def _page(target: str, out: Path, robot: str | None = None, **kw) -> Path:  # type: ignore[no-untyped-def]
    page = build_view(open_target(target, robot), **kw)
    write_page(out, page)
    assert network_addresses(page.html) == []
    return out


@pytest.fixture(scope="module")
def pages(tmp_path_factory, anthrob, sphere5):
    d = tmp_path_factory.mktemp("views")
    run = make_run_log(d / "run.parquet", robot="anthrob", n=200)
    session = d / "session.parquet"
    write_synthetic_session(session, sphere5, duration=20.0)
    return {"run": (_page(str(run), d / "run.html"), run), "session": (_page(str(session), d / "session.html"),
                                                                        session),
            "sphere5": _page("sphere5", d / "sphere5.html"),
            "hopper2": _page(str(HOPPER2 / "robot.toml"), d / "hopper2.html")}


def test_run_view(browser, pages, anthrob):
    html, log_path = pages["run"]
    log = read_run_log(log_path)
    t = log.frame["t"].to_numpy()
    a = Opened(browser, html, "#t=0.3")
    assert a.js("mskView.playing") is False and a.js("mskView.time") == pytest.approx(0.3)
    pic_a = not_blank(a)
    # the frame shown is the log's row at (or just before) the time asked for
    t_frame = a.js("mskView.frameTime")
    assert t_frame <= 0.3 + 1e-9 and 0.3 - t_frame < 0.05
    row = int(np.flatnonzero(np.isclose(t, t_frame))[0])
    alpha = columns_to_alpha(anthrob, log.frame[q_columns(anthrob, "q")].to_numpy()[row])
    check_drawn_where_msk_says(a, anthrob, alpha)
    # the time bar holds the log's events
    assert a.js("document.querySelectorAll('#msk-events div').length") == len(a.js("mskView.data.events")) > 0
    assert a.js("document.getElementById('msk-colorbar').textContent").startswith("measured muscle force [N]")
    a.close()
    b = Opened(browser, html, "#t=1.5")
    assert differs(pic_a, b.capture()), "#t=0.3 and #t=1.5 show the same picture"
    # the player: play, pause, seek
    b.js("document.getElementById('msk-play').click()")
    b.page.wait_for_function("mskView.time > 1.52", timeout=20_000)
    b.js("document.getElementById('msk-play').click()")
    assert b.js("mskView.playing") is False and b.page.url.split("#")[1].startswith("t=")
    b.close()


def test_session_view(browser, pages, sphere5):
    html, path = pages["session"]
    session = read_session(path, sphere5)
    a = Opened(browser, html, "#t=2")
    pic_a = not_blank(a)
    assert a.js("mskView.time") == pytest.approx(2.0)
    # the cloud of covered poses is drawn (hiding it changes the picture)
    a.show(cloud=False)
    assert differs(pic_a, a.capture())
    a.show(cloud=True)
    t_frame = a.js("mskView.frameTime")
    assert t_frame <= 2.0 + 1e-9 and 2.0 - t_frame < 0.05
    row = int(np.flatnonzero(np.isclose(session.t, t_frame))[0])
    check_drawn_where_msk_says(a, sphere5, session.alpha[row])
    a.close()
    b = Opened(browser, html, "#t=15")
    assert differs(pic_a, b.capture())
    b.close()


@pytest.mark.parametrize("name", ["sphere5", "hopper2"])
def test_robot_view(browser, pages, name, sphere5, hopper2):
    robot = {"sphere5": sphere5, "hopper2": hopper2}[name]
    a = Opened(browser, pages[name])
    pic0 = not_blank(a)
    check_drawn_where_msk_says(a, robot, robot.skeleton.neutral())
    # the sliders move the pose: every slider to its last value
    dofs, mode = slider_dofs(robot)
    idx = [len(d.values) - 1 for d in dofs]
    frame = a.js(f"mskView.setSliders({idx})")
    a.settle()
    alphas = slider_poses(robot, dofs, mode)
    assert 0 < frame < len(alphas)
    assert differs(pic0, a.capture())
    check_drawn_where_msk_says(a, robot, alphas[frame])
    assert a.js("document.querySelectorAll('#msk-sliders input').length") == len(dofs)
    a.close()


@pytest.mark.slow
def test_anthrob_robot_view_and_a_60s_run_view(browser, anthrob, tmp_path: Path):
    html = _page("anthrob", tmp_path / "anthrob.html")
    assert html.stat().st_size < 10e6
    a = Opened(browser, html)
    not_blank(a)
    check_drawn_where_msk_says(a, anthrob, anthrob.skeleton.neutral())
    a.close()
    run = make_run_log(tmp_path / "run60.parquet", robot="anthrob", n=6000)   # 2 x 30 s at 200 Hz
    html = _page(str(run), tmp_path / "run60.html")
    assert html.stat().st_size < 10e6
    b = Opened(browser, html, "#t=45")
    not_blank(b)
    b.close()
