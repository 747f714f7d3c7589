"""The live console in a real browser: headless Chromium (Debian's chromium + chromium-driver, Selenium).

A paced ``cosim run sbw_circle_rig.ssp --console`` run: a request without the token is refused, the
page's plots advance, an out-of-bounds ``mrac.k_1`` is refused with a message on the page, a good one
is applied, and the results CSV shows it from the macro step the events sidecar names; Stop ends the
run with its results kept; frames come only with new samples and stop while the page is hidden.
A hand-fed console: a fault column's change turns the page's safety bar red.  Also without a
browser: the token, the bounds, pause and resume.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from console_runs import start_console_run
from ssp_factory import ROOT

from cosim.engine.changes import events_path
from cosim.simulation import Results

STOP = 60.0  # s of simulated time, paced: the test stops the run itself long before


def start_run(tmp: Path, *extra: str) -> tuple[subprocess.Popen[str], str]:
    return start_console_run(["sbw_circle_rig.ssp", "--console", "--real-time", "--stop-time", str(STOP),
                              "-o", str(tmp / "rig.csv"), "-q", "--no-metrics",
                              "--console-signals", "mrac.e_1", "mrac.T_1", "sbw_plant.theta_1", *extra])


def post(url: str, body: dict[str, Any]) -> tuple[int, dict[str, Any]]:
    request = urllib.request.Request(url, data=json.dumps(body).encode(), method="POST",
                                     headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(request, timeout=30) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


def status_of(url: str) -> int:
    try:
        with urllib.request.urlopen(url, timeout=30) as r:
            return r.status
    except urllib.error.HTTPError as exc:
        return exc.code


def finish(proc: subprocess.Popen[str], timeout: float = 120) -> int:
    try:
        return proc.wait(timeout)
    finally:
        if proc.poll() is None:
            proc.kill()


def test_console_token_bounds_pause_resume_and_stop(tmp_path: Path) -> None:
    proc, url = start_run(tmp_path)
    try:
        base, token = url.split("/?token=")
        assert status_of(f"{base}/") == 403
        assert status_of(f"{base}/api/info?token=wrong{token}") == 403
        assert status_of(f"{base}/static/console.js") == 403
        assert status_of(url) == 200
        code, answer = post(f"{base}/api/set?token={token}", {"name": "mrac.k_1", "value": 1e6})
        assert code == 400 and "outside its bounds" in answer["error"]
        code, answer = post(f"{base}/api/set?token={token}", {"name": "mrac.T_1_limit", "value": 4.0})
        assert code == 400 and "not a tunable parameter" in answer["error"]
        code, answer = post(f"{base}/api/set", {"name": "mrac.k_1", "value": 4.0})
        assert code == 403
        code, answer = post(f"{base}/api/set?token={token}", {"name": "mrac.k_1", "value": 4.0})
        assert code == 200 and answer["event"]["new"] == 4.0, answer
        assert post(f"{base}/api/control?token={token}", {"action": "pause"})[0] == 200
        with urllib.request.urlopen(f"{base}/api/state?token={token}", timeout=30) as r:
            first = json.loads(r.read())["state"]
        time.sleep(0.5)
        with urllib.request.urlopen(f"{base}/api/state?token={token}", timeout=30) as r:
            second = json.loads(r.read())["state"]
        assert second["state"] == "paused" and second["time"] == first["time"]
        assert post(f"{base}/api/control?token={token}", {"action": "resume"})[0] == 200
        assert post(f"{base}/api/control?token={token}", {"action": "stop"})[0] == 200
        assert finish(proc) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    out = tmp_path / "rig.csv"
    results = Results.from_csv(out)
    assert 0.0 < results.time[-1] < STOP  # stopped early, its rows kept

    # the session replayed through --scenario: the same trajectories, bit for bit
    replay = tmp_path / "replay.csv"
    proc = subprocess.run([sys.executable, "-m", "cosim", "run", "sbw_circle_rig.ssp", "--scenario",
                           str(events_path(out)), "--stop-time", repr(float(results.time[-1])), "-o",
                           str(replay), "-q", "--no-metrics"], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    again = Results.from_csv(replay)
    assert len(again) == len(results) and "mrac.k_1" in again
    for name in again.names:
        np.testing.assert_array_equal(again[name], results[name], err_msg=name)


@pytest.fixture()
def browser(tmp_path: Path) -> Any:
    chromium, driver = shutil.which("chromium"), shutil.which("chromedriver")
    if not (chromium and driver):
        pytest.fail("the console's browser test needs Debian's chromium and chromium-driver: "
                    "sudo apt-get install -y chromium chromium-driver (.ci/run installs them)", pytrace=False)
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--window-size=1400,1000", f"--user-data-dir={tmp_path / 'chromium'}"):
        options.add_argument(flag)
    session = webdriver.Chrome(service=Service(driver), options=options)
    session.set_page_load_timeout(60)
    yield session
    session.quit()


def wait_for(condition: Any, timeout: float = 60.0, what: str = "") -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


def test_console_in_headless_chromium(tmp_path: Path, browser: Any) -> None:
    from selenium.webdriver.common.by import By

    proc, url = start_run(tmp_path)
    try:
        base = url.split("/?token=")[0]
        browser.get(base + "/")  # without the token: refused
        assert "missing or wrong console token" in browser.page_source
        browser.get(url)
        label = wait_for(lambda: browser.find_elements(By.CSS_SELECTOR, ".plot .label"), what="the plots")[0]

        def last_time() -> float:
            text = label.get_attribute("data-last") or ""
            return float(text) if text else -1.0

        first = wait_for(lambda: last_time() > 0.0 and last_time(), what="plot data")
        wait_for(lambda: last_time() > first + 0.2, what="the plot to advance")
        assert int(label.get_attribute("data-points") or 0) > 10

        # frames only for new samples (no idle animation loop), and none while the tab is hidden (headless
        # Chromium keeps its tabs visible: the page is told it is hidden as a browser tells it)
        counters = "return [window.consoleReceived(), window.consoleDrawn()]"
        received, drawn = browser.execute_script(counters)
        assert 0 < drawn <= received + 2  # + a resize's or a visibility change's frame
        visibility = ("Object.defineProperty(document, 'visibilityState', {configurable: true, "
                      "get: () => '%s'}); document.dispatchEvent(new Event('visibilitychange'));")
        browser.execute_script(visibility % "hidden")
        hidden_at = browser.execute_script(counters)
        wait_for(lambda: browser.execute_script(counters)[0] > hidden_at[0] + 5, what="messages while hidden")
        assert browser.execute_script(counters)[1] == hidden_at[1]
        browser.execute_script(visibility % "visible")
        wait_for(lambda: browser.execute_script(counters)[1] > hidden_at[1], what="frames once shown again")

        row = browser.find_element(By.CSS_SELECTOR, 'tr[data-name="mrac.k_1"]')
        field, button = row.find_element(By.TAG_NAME, "input"), row.find_element(By.TAG_NAME, "button")
        message = browser.find_element(By.ID, "message")
        field.send_keys("1e6")
        button.click()
        wait_for(lambda: "outside its bounds" in message.text, what="the refusal on the page")
        assert "error" in message.get_attribute("class")
        field.clear()
        field.send_keys("5")
        button.click()
        wait_for(lambda: message.text.startswith("mrac.k_1 = 5 from t ="), what="the change's confirmation")
        wait_for(lambda: row.find_element(By.CLASS_NAME, "current").text == "5", what="the new current value")
        browser.save_screenshot(str(tmp_path / "console.png"))
        browser.find_element(By.ID, "stop").click()
        assert finish(proc) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    out = tmp_path / "rig.csv"
    events = json.loads(events_path(out).read_text())["events"]
    assert [(e["variable"], e["new"], e["source"]) for e in events] == [("k_1", 5.0, "console")]
    t_change = events[0]["time"]
    results = Results.from_csv(out)
    k_1 = results["mrac.k_1"]
    # applied before the macro step at t_change: the rows up to t_change have the old gain, the rest the new
    before, after = results.time <= t_change + 1e-12, results.time > t_change + 1e-12
    assert before.any() and after.any()
    np.testing.assert_array_equal(k_1[before], 3.0)
    np.testing.assert_array_equal(k_1[after], 5.0)


def test_a_fault_turns_the_pages_safety_bar_red(browser: Any) -> None:
    """A hand-fed console (no run): the fault column's change reaches the page's safety bar."""
    from selenium.webdriver.common.by import By

    from cosim.console import Console
    from cosim.console.server import ConsoleServer

    console = Console(signals=["mrac.e_1"])
    columns = ["mrac.e_1", "sbw_sensors.fault", "mrac.k_1"]
    console.server = ConsoleServer(console)
    console.port = console.server.port
    console.server.start()
    try:
        console.start(columns, dict.fromkeys(columns))
        console.sample(0.0, (0.0, 0.0, 3.0))
        browser.get(console.url)
        bar = wait_for(lambda: browser.find_elements(By.ID, "safety"), what="the safety bar")[0]
        wait_for(lambda: "sbw_sensors.fault = 0" in bar.text, what="the fault column on the page")
        assert bar.get_attribute("class") == "ok"
        console.sample(1e-3, (0.0, 1.0, 3.0))  # the fault column alone changes
        wait_for(lambda: bar.get_attribute("class") == "fault", what="the bar to turn red")
        assert "sbw_sensors.fault = 1" in bar.text
    finally:
        console.server.stop()
