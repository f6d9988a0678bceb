"""The operator console in a real browser: headless Debian Chromium driven by selenium.

Each test starts a real ``--backend sim`` flight (the loopback emulator on real UDP sockets) as a
subprocess with the console on a free port, loads the page and checks what the page shows and what
its controls do to the emulated drone. The subprocess is killed in ``finally``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCREENSHOT = ROOT / "docs" / "console.png"

CHROMEDRIVER = shutil.which("chromedriver")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

pytestmark = pytest.mark.skipif(
    CHROMEDRIVER is None or CHROMIUM is None,
    reason="Debian chromium + chromium-driver are not installed (apt-get install chromium chromium-driver)",
)


class Flight:
    """A ``groundstation`` subprocess serving the console; stderr is collected by a thread."""

    def __init__(self, argv: list[str]) -> None:
        env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "groundstation", *argv],
            cwd=ROOT,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.lines.append(line)

    def url(self, timeout_s: float = 60.0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in self.lines:
                m = re.search(r"operator console: (http://\S+)", line)
                if m:
                    return m.group(1)
            if self.proc.poll() is not None:
                break
            time.sleep(0.1)
        raise AssertionError("no console URL on stderr:\n" + "".join(self.lines))

    def state(self, url: str) -> dict[str, Any]:
        with urllib.request.urlopen(url + "api/state", timeout=10) as response:
            data: dict[str, Any] = json.load(response)
        return data

    def post(self, url: str, body: dict[str, Any], path: str = "api/command") -> tuple[int, dict[str, Any]]:
        request = urllib.request.Request(
            url + path, data=json.dumps(body).encode(), headers={"Content-Type": "application/json"}
        )
        try:
            with urllib.request.urlopen(request, timeout=10) as response:
                return response.status, json.load(response)
        except urllib.error.HTTPError as exc:
            return exc.code, json.load(exc)

    def control(self, url: str, body: dict[str, Any]) -> tuple[int, dict[str, Any]]:
        return self.post(url, body, path="api/control")

    def finish(self, timeout_s: float = 60.0) -> str:
        out, _ = self.proc.communicate(timeout=timeout_s)
        return out

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(10)


@pytest.fixture
def browser(tmp_path: Path) -> Iterator[Any]:
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for arg in (
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        "--window-size=1400,1000",
        f"--user-data-dir={tmp_path / 'chromium-profile'}",
    ):
        options.add_argument(arg)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    try:
        yield driver
    finally:
        driver.quit()


def wait_for(what: str, check: Callable[[], Any], timeout_s: float, period_s: float = 0.1) -> Any:
    deadline = time.monotonic() + timeout_s
    last: Any = None
    while time.monotonic() < deadline:
        try:
            last = check()
        except Exception as exc:  # the page may be between two renders
            last = exc
        else:
            if last:
                return last
        time.sleep(period_s)
    raise AssertionError(f"timed out waiting for {what} (last: {last!r})")


def text(driver: Any, element_id: str) -> str:
    from selenium.webdriver.common.by import By

    return str(driver.find_element(By.ID, element_id).text)


def marker(driver: Any) -> tuple[float, float]:
    """The map's drone marker in world metres (the SVG is x right, -y down)."""
    from selenium.webdriver.common.by import By

    el = driver.find_element(By.ID, "drone")
    return float(el.get_attribute("cx")), -float(el.get_attribute("cy"))


def hold_key(driver: Any, key: str, seconds: float) -> None:
    from selenium.webdriver.common.action_chains import ActionChains

    ActionChains(driver).key_down(key).perform()
    time.sleep(seconds)
    ActionChains(driver).key_up(key).perform()


@pytest.mark.timeout(420)
def test_fly_console_map_teleop_deadman_and_land(browser: Any, tmp_path: Path) -> None:
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    flight = Flight(
        ["fly", "cea2012", "--backend", "sim", "--console", "--console-port", "0", "--no-keys", "--no-log"]
    )
    try:
        url = flight.url()
        browser.get(url)
        wait_for("the mission phase in the page", lambda: text(browser, "phase") == "mission", 90)
        assert re.fullmatch(r"\d+ %", text(browser, "battery")), text(browser, "battery")

        # The map's drone follows the emulated drone: it flies +x towards (12, 0) first. Each marker
        # reading is bracketed by two API readings (the drone moves ~2 m/s; the page lags a frame).
        def bracketed() -> tuple[float, float, float, float]:
            before = flight.state(url)["position_m"]
            x, y = marker(browser)
            after = flight.state(url)["position_m"]
            assert before[0] - 0.3 <= x <= after[0] + 0.3, (before, x, after)
            assert abs(y - after[1]) < 0.3
            return x, y, before[0], after[0]

        x0, _, _, api0 = bracketed()
        wait_for("the marker to move forward", lambda: marker(browser)[0] > x0 + 0.5, 30)
        x1, _, api1, _ = bracketed()
        assert x1 > x0 + 0.5 and api1 > api0 + 0.3  # the emulated drone moved, and the marker with it
        browser.save_screenshot(str(tmp_path / "console.png"))
        if os.environ.get("GROUNDSTATION_UPDATE_SCREENSHOT"):
            shutil.copyfile(tmp_path / "console.png", SCREENSHOT)

        # Space pauses the mission (hover); wait for the drone to slow down.
        browser.find_element(By.TAG_NAME, "body").send_keys(" ")
        wait_for("the mission paused", lambda: "paused" in text(browser, "mode"), 15)
        wait_for("the drone to slow down", lambda: flight.state(url)["speed_mps"] < 0.25, 30)
        before = flight.state(url)["position_m"]

        # D (roll right) takes manual control and moves the drone to its right: world -y.
        hold_key(browser, "d", 2.0)
        moved = flight.state(url)
        assert moved["operator"]["mode"] == "manual"
        assert moved["control_holder"] is not None
        assert moved["position_m"][1] < before[1] - 0.15, (before, moved["position_m"])
        # Others are read-only while the page holds control.
        status, body = flight.post(url, {"action": "pause", "client": "script"})
        assert status == 409 and moved["control_holder"] in body["error"]

        # Keys released: the dead-man hovers (PCMD flag 0) and the drone slows down.
        wait_for("the dead-man in the page", lambda: "dead-man" in text(browser, "mode"), 10)
        wait_for("a hover command", lambda: flight.state(url)["pcmd"]["flag"] == 0, 10)
        wait_for("the drone to stop after the dead-man", lambda: flight.state(url)["speed_mps"] < 0.3, 30)

        # W (nose down) flies forward: world +x at yaw 0.
        before = flight.state(url)["position_m"]
        hold_key(browser, "w", 1.5)
        after = flight.state(url)["position_m"]
        assert after[0] > before[0] + 0.15, (before, after)
        wait_for("the drone to stop again", lambda: flight.state(url)["speed_mps"] < 0.3, 30)

        # The page goes away while a key is held: the drone hovers, control is released.
        ActionChains(browser).key_down("a").perform()
        wait_for("teleop flying", lambda: flight.state(url)["pcmd"]["flag"] == 1, 10)
        browser.get("about:blank")
        wait_for("hover after the page left", lambda: flight.state(url)["pcmd"]["flag"] == 0, 10)
        gone = wait_for(
            "control released", lambda: (s := flight.state(url))["control_holder"] is None and s, 15
        )
        assert any("browser disconnected" in e["detail"] for e in gone["events"])
        ActionChains(browser).key_up("a").perform()
        browser.get(url)
        wait_for("the page back", lambda: text(browser, "phase") == "mission", 30)

        # Land lands: the emulator's navdata says LANDED, and the flight ends.
        browser.find_element(By.ID, "btn-land").click()
        wait_for("the LAND banner", lambda: text(browser, "banner") == "LAND active", 30)
        wait_for("LANDED in the page", lambda: text(browser, "flight-state") == "LANDED", 60)
        wait_for("phase done in the page", lambda: text(browser, "phase") == "done", 30)
        summary = json.loads(flight.finish().strip().splitlines()[-1])
        assert summary["failsafe"]["reasons"] == ["operator: land"]
        events = text(browser, "events")
        assert "operator: manual" in events and "operator: land" in events
    finally:
        flight.kill()


@pytest.mark.timeout(300)
def test_console_command_takeoff_then_emergency_cuts_the_motors(browser: Any) -> None:
    from selenium.webdriver.common.by import By

    flight = Flight(["console", "--backend", "sim", "--console-port", "0", "--no-keys", "--no-log"])
    try:
        url = flight.url()
        browser.get(url)
        wait_for("waiting for take-off", lambda: "waiting for take-off" in text(browser, "mode"), 60)
        wait_for("the preflight phase", lambda: text(browser, "phase") == "preflight", 60)
        wait_for("the take-off button", lambda: browser.find_element(By.ID, "btn-takeoff").is_enabled(), 10)
        # A script takes control: the page turns read-only and says who holds control.
        assert flight.control(url, {"op": "take", "client": "script"}) == (200, {"control_holder": "script"})
        wait_for("read-only", lambda: text(browser, "control-status") == "control: script (read-only)", 10)
        assert not browser.find_element(By.ID, "btn-takeoff").is_enabled()
        assert browser.find_element(By.ID, "btn-emergency").is_enabled()  # never locked out
        assert flight.control(url, {"op": "release", "client": "script"})[0] == 200
        wait_for(
            "the take-off button again", lambda: browser.find_element(By.ID, "btn-takeoff").is_enabled(), 10
        )
        browser.find_element(By.ID, "btn-takeoff").click()
        wait_for("airborne (mission phase)", lambda: text(browser, "phase") == "mission", 60)
        assert "FLY" in text(browser, "state-bits").split()

        browser.find_element(By.ID, "btn-emergency").click()
        browser.find_element(By.ID, "confirm-yes").click()  # the one confirmation
        wait_for(
            "EMERGENCY and not FLY in the state bits",
            lambda: (
                "EMERGENCY" in text(browser, "state-bits").split()
                and "FLY" not in text(browser, "state-bits").split()
            ),
            30,
        )
        summary = json.loads(flight.finish().strip().splitlines()[-1])
        assert summary["failsafe"]["action"] == "EMERGENCY_STOP"
        assert "operator: emergency" in text(browser, "events")
    finally:
        flight.kill()
