"""The web faceplate in a real headless Chromium during a real-time run (speed-up 20).

Open the faceplate, start the autotuner, see the phase advance and the trend grow, accept
the suggestion; the PID's parameters change, bumplessly, in the image.  A write without
the CSRF token and a setpoint outside its range are refused and change nothing.
Skipped only when Chromium or its driver is not installed (``.ci/run`` installs both).
"""

from __future__ import annotations

import json
import os
import shutil
import time
import urllib.error
import urllib.request

import numpy as np
import pytest
from hmi_runtime import PASSWORD, VIEWER_PASSWORD, HmiRun

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")
webdriver = pytest.importorskip("selenium.webdriver")
if not (CHROMIUM and CHROMEDRIVER):
    pytest.skip("Chromium or chromedriver is not installed (Debian packages chromium, "
                "chromium-driver; .ci/run installs them)", allow_module_level=True)
from selenium.webdriver.chrome.service import Service  # noqa: E402
from selenium.webdriver.common.by import By  # noqa: E402


@pytest.fixture
def browser(tmp_path):
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--no-first-run",
                "--disable-dev-shm-usage", "--window-size=1400,1250",
                f"--user-data-dir={tmp_path / 'chromium-profile'}"):
        opts.add_argument(arg)
    drv = webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=opts)
    drv.set_page_load_timeout(30)
    try:
        yield drv
    finally:
        drv.quit()


def _text(drv, elem_id):
    return drv.find_element(By.ID, elem_id).text


def _until(run, drv, predicate, timeout, what):
    run.wait(lambda: predicate(drv), timeout, what)


def test_faceplate_start_watch_accept_in_headless_chromium(tmp_path, monkeypatch, browser):
    monkeypatch.setenv("SOFTPLC_HMI_PASSWORD", PASSWORD)
    monkeypatch.setenv("SOFTPLC_HMI_VIEWER_PASSWORD", VIEWER_PASSWORD)
    with HmiRun(tmp_path, opcua=False) as run:
        drv = browser
        drv.get(run.web_url)  # ?token=... is traded for a session cookie
        assert drv.current_url.endswith("/loop/lower_tank")
        _until(run, drv, lambda d: _text(d, "link") == "live", 20, "the event stream")
        _until(run, drv, lambda d: _text(d, "state") == "WAIT", 60, "WAIT on the page")
        start = drv.find_element(By.ID, "btn-start")
        assert start.is_enabled()
        assert not drv.find_element(By.ID, "btn-accept").is_enabled()

        # a setpoint outside its range is refused with the reason and changes nothing
        sp = drv.find_element(By.ID, "sp-input")
        sp.clear()
        sp.send_keys("5")
        drv.find_element(By.CSS_SELECTOR, "#sp-form button").click()
        _until(run, drv, lambda d: "refused" in _text(d, "msg"), 10, "the refusal")
        assert "outside its range" in _text(drv, "msg")
        assert run.session.r0 == 0.15

        # a POST without the CSRF token is refused (same session cookie)
        cookie = "; ".join(f"{c['name']}={c['value']}" for c in drv.get_cookies())
        req = urllib.request.Request(
            run.web_url.split("?")[0] + "api/command", method="POST",
            data=json.dumps({"loop": "lower_tank", "name": "start"}).encode(),
            headers={"Content-Type": "application/json", "Cookie": cookie})
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(req, timeout=10)
        assert err.value.code == 403
        assert run.session.plan[0][0] == "WAIT"

        start.click()
        _until(run, drv, lambda d: _text(d, "state") == "AUTOTUNE", 10, "AUTOTUNE on the page")
        n0 = int(_text(drv, "trend-count"))
        phases = []
        deadline = time.monotonic() + 120
        while _text(drv, "state") != "CONFIRM":
            ph = _text(drv, "phase")
            if not phases or phases[-1] != ph:
                phases.append(ph)
            assert time.monotonic() < deadline, f"no suggestion; phases {phases}"
            time.sleep(0.1)
        assert phases[:1] == ["NOISE"] and "RELAY" in phases, phases
        assert int(_text(drv, "trend-count")) > n0 + 20  # the trend grew
        assert _text(drv, "progress-text").startswith("suggestion waits")

        accept = drv.find_element(By.ID, "btn-accept")
        _until(run, drv, lambda d: d.find_element(By.ID, "btn-accept").is_enabled(), 5,
               "the Accept button")
        _until(run, drv, lambda d: _text(d, "sug-K") not in ("", "–"), 10, "the suggestion")
        suggested_k = float(_text(drv, "sug-K"))
        accept.click()
        _until(run, drv, lambda d: _text(d, "msg") == "accept: done", 10, "the acceptance")
        run.wait(lambda: run.session.plan[0][0] != "CONFIRM", 10, "the parameter change")
        _until(run, drv, lambda d: _text(d, "cur-K") == _text(d, "sug-K"), 10,
               "the new K on the page")
        assert abs(run.session.pid.K - suggested_k) <= 1e-3 * suggested_k
        shot = os.environ.get("SOFTPLC_HMI_SCREENSHOT")
        if shot:
            time.sleep(3.0)
            drv.save_screenshot(shot)

    # bumpless, in the image: the scan where K changed moved the CV no more than the
    # scans before it did
    rows = np.array(run.recorder.rows)
    change = int(np.flatnonzero(np.diff(rows[:, 2]))[-1]) + 1
    du = np.abs(np.diff(rows[:, 1]))
    before = du[change - 51:change - 1]
    assert rows[change, 2] != rows[change - 1, 2]
    assert du[change - 1] <= 5 * np.median(before) + 1e-3, (du[change - 1], np.median(before))
    assert json.loads(run.audit()[-1])["user"] == "token"
