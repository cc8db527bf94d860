"""Shared by the browser tests and benchmarks/ui_figures.py: start `appl ui` on a free loopback port in a
subprocess, and Debian's chromium through Playwright (its own browser download is not used)."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = os.environ.get("APPL_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--headless", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]


def browser_missing() -> str:
    """Why the browser tests cannot run here ('' when they can)."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright is not installed (pip install playwright)"
    try:
        import fastapi  # noqa: F401
        import uvicorn  # noqa: F401
    except ImportError:
        return "the ui extra is not installed (pip install -e '.[ui]')"
    if not (Path(CHROMIUM).exists() or shutil.which(CHROMIUM)):
        return f"no chromium at {CHROMIUM} (apt-get install chromium, or set APPL_CHROMIUM)"
    return ""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def health(url: str) -> dict | None:
    try:
        with urllib.request.urlopen(url + "health", timeout=2) as r:
            return json.loads(r.read())
    except OSError:
        return None


@contextmanager
def ui_server(folder: Path, world: str = "course:appld", extra: tuple = (), port: int | None = None):
    """`appl ui WORLD` serving on 127.0.0.1, its dataset in folder/ds.appldata; yields (url, process)."""
    port = port or free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src") + os.pathsep + os.environ.get("PYTHONPATH", "")}
    log = open(folder / f"server-{port}.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "appl", "ui", world, "--port", str(port), "--out",
                             str(folder / "ds.appldata"), *extra], cwd=folder, env=env, stdout=log,
                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}/"
    try:
        deadline = time.monotonic() + 240  # the first start after an install compiles the kernels
        while health(url) is None:
            if proc.poll() is not None:
                raise RuntimeError(f"appl ui exited ({proc.returncode}): {(folder / f'server-{port}.log').read_text()}")
            if time.monotonic() > deadline:
                raise RuntimeError("appl ui did not answer within 240 s")
            time.sleep(0.2)
        yield url, proc
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
        log.close()


@contextmanager
def chromium():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield browser
        finally:
            browser.close()


def wait_for(page, js: str, timeout: float = 20.0, what: str = ""):
    """Poll a JavaScript expression in the page until it is truthy; its value."""
    deadline = time.monotonic() + timeout
    while True:
        value = page.evaluate(js)
        if value:
            return value
        if time.monotonic() > deadline:
            shown = page.evaluate("[document.querySelector('#message')?.textContent,"
                                  " document.querySelector('#errors')?.textContent]")
            raise AssertionError(f"timed out after {timeout} s waiting for {what or js}; the page says {shown}")
        page.wait_for_timeout(50)


def frame(page) -> dict:
    return page.evaluate("window.appl.S.frame")


def open_page(browser, url: str):
    page = browser.new_page(viewport={"width": 1260, "height": 900})
    page.goto(url)
    wait_for(page, "window.appl.S.connected && window.appl.S.frame && window.appl.S.world", 30, "the first frame")
    return page


def median(xs):
    s = sorted(xs)
    return s[len(s) // 2] if s else float("nan")
