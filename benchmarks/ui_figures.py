"""The figures of `appl ui` in Debian's chromium (headless, Playwright): frames drawn and data frames received
per second, the real-time factor at each speed, and the input-to-motion latency (key press while standing
still -> the first frame in the page that shows the robot moving).

    PYTHONPATH=src python benchmarks/ui_figures.py [--world course:appld] [--presses 20] [--seconds 10] [--quick]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from ui_harness import browser_missing, chromium, frame, median, open_page, ui_server, wait_for  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", default="course:appld")
    ap.add_argument("--presses", type=int, default=20, help="key presses for the latency")
    ap.add_argument("--seconds", type=float, default=10.0, help="wall seconds watched per speed")
    ap.add_argument("--quick", action="store_true", help="5 presses, 3 s per speed")
    args = ap.parse_args()
    if args.quick:
        args.presses, args.seconds = 5, 3.0
    why = browser_missing()
    if why:
        print(f"ui_figures: {why}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp, ui_server(Path(tmp), args.world) as (url, _), chromium() as b:
        page = open_page(b, url)
        page.evaluate("() => { document.querySelector('#vmax').value = '0.3'; }")
        page.click("#drive")
        wait_for(page, "window.appl.S.frame.mode === 'drive'")
        for _ in range(args.presses):
            page.keyboard.down("w")
            page.wait_for_timeout(250)
            page.keyboard.up("w")
            wait_for(page, "Math.abs(window.appl.S.frame.vel[0]) < 0.02", 5)
            page.wait_for_timeout(100)
        lat = page.evaluate("window.appl.stats.latencies")
        page.click("#stop")
        rows = []
        for speed in (1, 2, 4):
            page.select_option("#speed", str(speed))
            page.click("#watch")
            wait_for(page, "window.appl.S.frame.mode === 'auto'")
            page.wait_for_timeout(int(args.seconds * 1000))
            st = page.evaluate("({draw: window.appl.stats.drawFps, data: window.appl.stats.fps})")
            f = frame(page)
            rows.append((speed, st["draw"], st["data"], f["stats"]["rtf"], f["stats"]["tick_ms"], f["mode"]))
            page.click("#stop")
    import os

    print(f"appl ui figures: {args.world}, chromium headless, loopback, {os.cpu_count()} cores")
    print(f"input-to-motion latency: median {median(lat):.0f} ms, max {max(lat):.0f} ms, min {min(lat):.0f} ms "
          f"(n={len(lat)})")
    print("speed  drawn fps  data frames/s  sim s per wall s  ms per tick  mode at the end")
    for speed, draw, data, rtf, ms, mode in rows:
        print(f"{speed:>4}x  {draw:>9.0f}  {data:>13.0f}  {rtf:>16.2f}  {ms:>11.2f}  {mode}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
