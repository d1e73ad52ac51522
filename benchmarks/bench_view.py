"""How big an ``msk view`` page is and how long it takes to open from file:// in headless Chromium.

    python benchmarks/bench_view.py VIEW.html [--repeat 5] [--screenshot PNG --at SECONDS]

Opens the page ``--repeat`` times in a fresh tab of one headless Chromium (the OS package, software WebGL)
and prints the file size and, per opening, the time from navigation start until meshcat's first frame is
drawn (``mskView.firstFrameMs``: ``performance.now()`` when the first ``render()`` with msk's scene
returned) and until the page's script had built the scene (the ``msk-ready`` performance mark; the rest
is the browser's first frame: layout, and WebGL compiling the shaders), then the medians.  With
``--screenshot`` it also writes a PNG of the page paused at ``--at`` seconds (``VIEW.html#t=SECONDS``),
as docs/img/anthrob-dsc-view.png was made.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("page", type=Path)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    ap.add_argument("--screenshot", type=Path)
    ap.add_argument("--at", type=float, default=10.0)
    ap.add_argument("--size", default="1200x750", help="viewport WIDTHxHEIGHT of the screenshot")
    a = ap.parse_args()
    from playwright.sync_api import sync_playwright

    url = a.page.resolve().as_uri()
    print(f"{a.page}: {a.page.stat().st_size / 1e6:.2f} MB")
    times: list[float] = []
    readies: list[float] = []
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=a.chromium, args=ARGS)
        for i in range(a.repeat):
            page = b.new_page(viewport={"width": 1200, "height": 750})
            errors: list[str] = []
            page.on("pageerror", lambda e, errors=errors: errors.append(str(e)))
            page.on("console", lambda m, errors=errors: errors.append(m.text) if m.type == "error" else None)
            page.goto(url + f"#t={a.at}")
            page.wait_for_function("window.mskView && window.mskView.firstFrameMs !== null", timeout=120_000)
            ms = float(page.evaluate("mskView.firstFrameMs"))
            ready = float(page.evaluate("performance.getEntriesByName('msk-ready')[0].startTime"))
            times.append(ms)
            readies.append(ready)
            print(f"  opening {i + 1}: scene built after {ready:.0f} ms, first frame after {ms:.0f} ms"
                  + (f"; console errors {errors}" if errors else ""))
            page.close()
        if a.screenshot is not None:
            w, h = (int(x) for x in a.size.split("x"))
            page = b.new_page(viewport={"width": w, "height": h})
            page.goto(url + f"#t={a.at}")
            page.wait_for_function("window.mskView && window.mskView.firstFrameMs !== null", timeout=120_000)
            page.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
            page.screenshot(path=str(a.screenshot))
            print(f"wrote {a.screenshot}")
        b.close()
    print(f"median first frame {statistics.median(times):.0f} ms over {len(times)} openings "
          f"(min {min(times):.0f}, max {max(times):.0f}); median scene built {statistics.median(readies):.0f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
