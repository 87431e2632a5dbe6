"""The operator console in a real headless browser (Debian's chromium, driven by Playwright).

``python -m wlocomotion.runtime --deploy <blind> --virtual --vx 0.5 --console PORT --console-wait`` runs as a user would run
it: the controller against the VirtualRobot over a pty, the console in its child process. The test opens the
page, waits for live data and the policy phase, checks that the traces advance and takes a screenshot; opens
a second tab (read-only while the first is open, the operator once it closes) and presses the stop button
there; then reads the run's summary: the VirtualRobot's own record of the HOLD and LIMP it received, and the
stop reason the controller reports.
"""

import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from wlocomotion.console.headless import CHROMIUM_ARGS, VIEWPORT, chromium_launcher, desk_cpus, find_chromium

pytest.importorskip("viser", reason="the console extra is not installed (pip install -e '.[console]')")
sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (the dev extra)")
CHROMIUM = find_chromium()
pytestmark = [
    pytest.mark.skipif(
        CHROMIUM is None, reason="no browser: Debian's chromium is not installed (apt-get install chromium)"
    ),
    pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a POSIX pty"),
]

REPO = Path(__file__).resolve().parent.parent
BLIND = REPO / "docs/results/models/trot_blind_cpu"
STOP = "Stop robot (safe stop)"
POLL_MS = 200
"""How often a ``wait_for_function`` reads the page: Playwright's default reads ``innerText`` (a layout of the
whole page) at every animation frame, which on the desk's one core starves the page it is waiting for."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Output:
    """Lines of a child's merged stdout/stderr with the time each arrived, collected by a thread."""

    def __init__(self, proc):
        self.proc = proc
        self.lines: list[tuple[float, str]] = []
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append((time.monotonic(), line.rstrip("\n")))

    def wait_for(self, pattern: str, timeout: float) -> tuple[float, re.Match]:
        """``(arrival time, match)`` of the first line matching ``pattern``."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for t, line in self.lines:
                if m := re.search(pattern, line):
                    return t, m
            if self.proc.poll() is not None:
                break
            time.sleep(0.2)
        raise AssertionError(f"no line matching {pattern!r}:\n{self.tail()}")

    def tail(self, n: int = 40) -> str:
        return "\n".join(line for _, line in self.lines[-n:])

    @property
    def text(self) -> str:
        self._thread.join(timeout=10)
        return "\n".join(line for _, line in self.lines)


ROBOT_CPUS, DESK_CPUS = desk_cpus()
"""The robot side (controller, VirtualRobot) and the operator's desk (console, browser) on separate cores:
on the robot the drivers are microcontrollers and the browser is on the operator's machine."""


def _cycle(page) -> int:
    return int(re.search(r"cycle (\d+)", page.inner_text("body")).group(1))


class Starved(Exception):
    """The sensor watchdog stopped the robot before the policy phase: the host starved the pty."""


def test_console_in_headless_chromium_drives_the_safe_stop(tmp_path):
    # another job on the shared 2-core test machine can hold the pty past the sensor watchdog's 30 ms while
    # the robot stands up: such a run is repeated once; any other stop fails the test
    for attempt in (1, 2):
        folder = tmp_path / f"run{attempt}"
        folder.mkdir()
        try:
            return _drive_console(folder)
        except Starved as stop:
            print(f"run {attempt} starved: {stop}")
    raise AssertionError("the sensor watchdog stopped both runs before the policy phase")


def _drive_console(tmp_path):
    port = _free_port()
    cmd = [sys.executable, "-m", "wlocomotion.runtime", "--deploy", str(BLIND), "--virtual", "--vx", "0.5"]
    cmd += ["--console", str(port), "--console-wait", "--seconds", "300", "--ramp", "1.0", "--settle", "0.5"]
    cmd += ["--status-every", "0", "--console-cpus", *map(str, DESK_CPUS)]
    env = {**os.environ, "PYTHONPATH": str(REPO), "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        cmd,
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        preexec_fn=lambda: os.sched_setaffinity(0, ROBOT_CPUS),  # taskset: the VirtualRobot's process inherits it
    )
    out = Output(proc)
    try:
        with sync_api.sync_playwright() as pw:
            # the browser and both tabs' processes start while the console builds its twin: starting a browser
            # process stalls a 2-core machine for tens of milliseconds, past the controller's 30 ms watchdog
            browser = pw.chromium.launch(
                executable_path=chromium_launcher(tmp_path, CHROMIUM, DESK_CPUS), args=CHROMIUM_ARGS
            )
            page = browser.new_page(viewport=VIEWPORT)
            second = browser.new_page(viewport=VIEWPORT)
            _, m = out.wait_for(r"console: (http://127\.0\.0\.1:\d+) \(the first tab", timeout=300)
            url = m.group(1)
            assert url == f"http://127.0.0.1:{port}"
            # --console-wait: the robot starts once the first tab is open
            t0 = time.monotonic()
            page.goto(url)
            page.get_by_text("This tab is the operator").wait_for(timeout=120_000)
            t_operator = time.monotonic() - t0
            t_loop, _ = out.wait_for(r"^running: ", timeout=60)
            try:
                page.wait_for_function(
                    "/phase:\\s*(policy|stopped)/.test(document.body.innerText)", polling=POLL_MS, timeout=120_000
                )
            except sync_api.TimeoutError:
                raise AssertionError(page.inner_text("body")[:600] + "\n" + out.tail()) from None
            body = page.inner_text("body")
            if "phase: policy" not in body:
                stop = re.search(r"last stop: .*", body).group(0)
                if stop.startswith("last stop: sensor watchdog"):
                    raise Starved(stop)
                raise AssertionError("the controller stopped before the policy phase: " + stop)
            # the traces advance: the cycle counter and the joint chart move on
            chart = page.locator(".uplot canvas").first  # its pixels, read without waiting for a stable frame
            c1, shot1 = _cycle(page), chart.evaluate("c => c.toDataURL()")
            time.sleep(1.5)
            c2, shot2 = _cycle(page), chart.evaluate("c => c.toDataURL()")
            print(f"cycles {c1} -> {c2} in 1.5 s")
            assert c2 - c1 >= 60, (c1, c2)  # 150 at 100 Hz; the page refreshes at 5 Hz
            assert shot1 != shot2
            assert re.search(r"mirroring latency: p50 [\d.]+ ms", page.inner_text("body"))
            page.screenshot(path=str(tmp_path / "console.png"), timeout=120_000)
            assert (tmp_path / "console.png").stat().st_size > 20_000
            assert page.get_by_role("button", name=STOP).is_enabled()
            # a second operator: read-only while the first tab stays connected. The first tab is frozen meanwhile
            # (its connection open, its scripts and drawing paused): with no GPU, its software-WebGL 3D view
            # would take most of the desk's one core from the loading tab
            frozen = page.context.new_cdp_session(page)
            frozen.send("Page.setWebLifecycleState", {"state": "frozen"})
            t1 = time.monotonic()
            second.goto(url)
            second.get_by_text("Read-only view").wait_for(timeout=180_000)
            print(f"page loads: operator tab {t_operator:.1f} s, read-only tab {time.monotonic() - t1:.1f} s")
            assert second.get_by_role("button", name=STOP).is_disabled()
            frozen.send("Page.setWebLifecycleState", {"state": "active"})
            # the operator's tab closes: the run goes on, the remaining tab takes the stop button over
            page.close()
            out.wait_for(r"console: operator tab \d+ closed; the robot loop goes on .*tab \d+ now holds", 10)
            # the page's updates wait on a loaded 2-core machine (the read-only tab took 25 s to load there): the
            # UI waits are generous; the stop's own timing is the drivers' HOLD log, asserted below
            second.get_by_text("This tab is the operator").wait_for(timeout=60_000)
            assert second.get_by_role("button", name=STOP).is_enabled()
            # the stop button: the controller's safe stop, with its reason on the page
            second.get_by_role("button", name=STOP).click()
            second.wait_for_function(
                "document.body.innerText.includes('last stop: operator stop (console)')",
                polling=POLL_MS,
                timeout=60_000,
            )
            second.wait_for_function(
                "document.body.innerText.includes('STOPPED, LIMP')", polling=POLL_MS, timeout=60_000
            )
            second.screenshot(path=str(tmp_path / "console_stopped.png"), timeout=120_000)
            second.close()
            out.wait_for(r"console: operator tab \d+ closed; .*the next tab to open gets the stop button", 10)
            browser.close()
        time.sleep(1.0)  # no tab open: the loop goes on
        proc.send_signal(signal.SIGINT)  # Ctrl-C ends the run; the stop keeps its reason
        t_end = time.monotonic()
        assert proc.wait(timeout=60) == 1  # a safety stop
    finally:
        if proc.poll() is None:
            proc.kill()
    text = out.text
    summary = json.loads(next(line for line in reversed(text.splitlines()) if line.startswith('{"phase"')))
    print({k: summary[k] for k in ("stop_reason", "stop_mode", "cycles", "interrupted", "console", "virtual_robot")})
    assert summary["stop_reason"] == "operator stop (console)" and summary["stop_mode"] == "LIMP"
    assert summary["interrupted"] and summary["console"]["stop_requests"] == 1 and summary["console"]["ignored"] == 0
    received = summary["virtual_robot"]["stop_received_ms"]
    assert 0 <= received["HOLD"] < 50  # the drivers had HOLD within milliseconds of the stop
    assert 400 <= received["LIMP"] - received["HOLD"] <= 700  # HOLD for stop_hold_s (0.5 s), then LIMP
    slots = summary["timing"]["cycles"] + summary["timing"]["skipped_cycles"]
    assert (
        slots >= 100 * (t_end - t_loop) - 100
    )  # every cycle slot until Ctrl-C: tabs opening and closing did not stop the loop
    assert "error: stopped by operator stop (console)" in text
    assert re.search(r"console: tab \d+ connected, operator", text)
    assert re.search(r"console: tab \d+ connected, read-only", text)
    assert re.search(r"console: stop pressed in tab \d+: \*\*Safe stop requested\*\*", text)
