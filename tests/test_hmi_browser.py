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
        deadline = time.monotonic() + 240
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


_FETCH = """
const [body, done] = [arguments[0], arguments[arguments.length - 1]];
const csrf = document.querySelector('meta[name="hmi-csrf"]').content;
fetch("/api/command", {method: "POST", credentials: "same-origin",
  headers: {"Content-Type": "application/json", "X-CSRF-Token": csrf},
  body: JSON.stringify(body)})
  .then(async (r) => done([r.status, await r.json()]))
  .catch((e) => done([0, String(e)]));
"""


def test_faceplate_refusals_and_live_stale_stopped_in_headless_chromium(tmp_path, monkeypatch,
                                                                         browser):
    """Each refusal made from the page (its forms, and the page's own fetch with its CSRF
    token): the HTTP status of its kind, the reason on the page, one audit line, nothing
    changed; then the link: live, stale (no update), stopped (how and when)."""
    monkeypatch.setenv("SOFTPLC_HMI_PASSWORD", PASSWORD)
    monkeypatch.setenv("SOFTPLC_HMI_VIEWER_PASSWORD", VIEWER_PASSWORD)
    with HmiRun(tmp_path, opcua=False, settle=2.0, window=400.0, stale_s=2.0) as run:
        drv = browser
        drv.get(run.web_url)
        _until(run, drv, lambda d: _text(d, "link") == "live", 20, "the event stream")
        run.wait(lambda: run.session.plan[0][0] == "VALIDATE", 30, "the first VALIDATE")
        _until(run, drv, lambda d: _text(d, "state") == "VALIDATE", 10, "VALIDATE on the page")
        before = (run.session.pid.K, run.session.r0, run.session.pid.mode)
        statuses = []

        def refused_on_page(form, value, status, words):
            n0 = len(run.audit())
            field = drv.find_element(By.ID, f"{form}-input")
            if field.tag_name == "select":
                field.find_element(By.XPATH, f"option[. = '{value}']").click()
            else:
                field.clear()
                field.send_keys(value)
            drv.execute_script("document.getElementById('msg').textContent = ''")
            drv.find_element(By.CSS_SELECTOR, f"#{form}-form button").click()
            _until(run, drv, lambda d: "refused" in _text(d, "msg"), 10, f"{form} refused")
            msg = drv.find_element(By.ID, "msg")
            statuses.append(int(msg.get_attribute("data-status")))
            assert statuses[-1] == status and words in msg.text, msg.text
            lines = run.audit()[n0:]
            assert len(lines) == 1 and json.loads(lines[0])["outcome"] == "refused", lines

        refused_on_page("sp", "5", 422, "outside its range")
        refused_on_page("mode", "MANUAL", 409, "cannot change during VALIDATE")
        for body, status, kind in (
                ({"name": "K", "value": 20.0}, 409, "state"),
                ({"name": "K", "value": "20"}, 422, "type"),
                ({"name": "K", "value": 1e9}, 422, "range"),
                ({"name": "PV", "value": 0.1}, 403, "read_only"),
                ({"name": "Kp", "value": 1.0}, 404, "unknown"),
                ({"name": "start"}, 409, "state")):
            n0 = len(run.audit())
            code, reply = drv.execute_async_script(_FETCH, {"loop": "lower_tank", **body})
            statuses.append(code)
            assert (code, reply["ok"], reply["kind"]) == (status, False, kind), (body, reply)
            lines = [json.loads(x) for x in run.audit()[n0:]]
            assert len(lines) == 1 and lines[0]["kind"] == kind, lines
        assert (run.session.pid.K, run.session.r0, run.session.pid.mode) == before
        assert run.driver.counts["accepted"] == 0
        assert [s for s in statuses if s == 200] == []  # no refused write answered Good

        # live -> stale: the runtime publishes nothing (a hung scan) for longer than stale_s
        link = drv.find_element(By.ID, "link")
        live_colour = link.value_of_css_property("background-color")
        publish = run.driver.housekeeping
        monkeypatch.setattr(run.driver, "housekeeping", lambda image, now: None)
        _until(run, drv, lambda d: _text(d, "link").startswith("stale: no update for"), 10,
               "the stale state")
        assert drv.find_element(By.ID, "link").get_attribute("data-state") == "stale"
        assert "(last at " in _text(drv, "link")
        stale_colour = link.value_of_css_property("background-color")
        monkeypatch.setattr(run.driver, "housekeeping", publish)
        _until(run, drv, lambda d: _text(d, "link") == "live", 10, "live again")

        # stopped: how and when, and the buttons off
        run.executor.request_stop("stopped by the test")
        _until(run, drv, lambda d: _text(d, "link").startswith("stopped at "), 15,
               "the stopped state")
        text = _text(drv, "link")
        assert "stopped by the test" in text and ", t = " in text, text
        assert link.get_attribute("data-state") == "stopped"
        stopped_colour = link.value_of_css_property("background-color")
        assert len({live_colour, stale_colour, stopped_colour}) == 3
        assert not drv.find_element(By.ID, "btn-start").is_enabled()
