"""The workbench in a real browser: Debian's chromium, headless, driven through chromedriver by
selenium, against the real `auxetic` binary on a random port with its own data directory.

tools/test.sh installs chromium, chromium-driver, selenium, pytest and Pillow and runs this file.
`AUXETIC_BIN` names the binary (default: target/debug/auxetic); `WORKBENCH_SHOTS` a folder for
the screenshots (default: target/browser).
"""

import hashlib
import io
import json
import os
import re
import subprocess
import tempfile
import threading
import time
import urllib.parse
import urllib.request
import uuid
from pathlib import Path

import pytest
from PIL import Image
from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.common.exceptions import StaleElementReferenceException
from selenium.webdriver.common.by import By
from selenium.webdriver.common.keys import Keys
from selenium.webdriver.support import expected_conditions as EC
from selenium.webdriver.support.ui import Select, WebDriverWait

from dome import cap_obj, dome_obj

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("AUXETIC_BIN", ROOT / "target" / "debug" / "auxetic"))
SHOTS = Path(os.environ.get("WORKBENCH_SHOTS", ROOT / "target" / "browser"))
CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
# The flags these machines need (root, no GPU, no network but loopback).
CHROMIUM_FLAGS = [
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-default-apps",
    "--disable-extensions",
    "--window-size=1280,1000",
]


class Server:
    """`auxetic serve` on 127.0.0.1:0; its stderr is kept to check that no log holds the key."""

    def __init__(self, data_dir):
        # Short leases so a cancellation reaches the worker quickly; a short pause at every
        # stage so a job is running long enough to be cancelled through the page.
        env = dict(os.environ, AUXETIC_SSE_POLL_MS="100", AUXETIC_POLL_MS="100", AUXETIC_LEASE_MS="1500",
                   AUXETIC_TEST_STAGE_DELAY_MS="400", RUST_LOG="info")
        self.process = subprocess.Popen(
            [str(BIN), "serve", "--listen", "127.0.0.1:0", "--data-dir", str(data_dir)],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, text=True)
        self.log = []
        listening = threading.Event()

        def read():
            for line in self.process.stderr:
                self.log.append(line)
                m = re.search(r"auxetic: listening on (http://\S+)", line)
                if m:
                    self.url = m.group(1)
                    listening.set()
            listening.set()

        threading.Thread(target=read, daemon=True).start()
        if not listening.wait(60) or not hasattr(self, "url"):
            raise RuntimeError("auxetic serve did not start:\n" + "".join(self.log))
        # The first start prints the initial key once, by design; what follows must not.
        self.startup_lines = len(self.log)
        self.key = (Path(data_dir) / "initial-api-key").read_text().strip()

    def stop(self):
        self.process.terminate()
        self.process.wait(30)


@pytest.fixture(scope="module")
def server():
    with tempfile.TemporaryDirectory() as data:
        s = Server(data)
        yield s
        s.stop()
        assert s.key not in "".join(s.log[s.startup_lines:]), "the API key appears in the server's log"


@pytest.fixture(scope="module")
def browser():
    with tempfile.TemporaryDirectory() as profile:
        options = webdriver.ChromeOptions()
        options.binary_location = CHROMIUM
        for flag in CHROMIUM_FLAGS + [f"--user-data-dir={profile}"]:
            options.add_argument(flag)
        options.set_capability("goog:loggingPrefs", {"browser": "ALL", "performance": "ALL"})
        driver = webdriver.Chrome(options=options, service=Service(CHROMEDRIVER))
        driver.set_script_timeout(60)
        yield driver
        driver.quit()


def api(server, method, path, body=None, content_type=None):
    """One request to the server's API with the key as bearer; the decoded JSON answer."""
    headers = {"Authorization": f"Bearer {server.key}"}
    if content_type:
        headers["Content-Type"] = content_type
    req = urllib.request.Request(server.url + path, data=body, method=method, headers=headers)
    with urllib.request.urlopen(req, timeout=60) as answer:
        data = answer.read()
    return json.loads(data) if data else None


def submit_job(server, obj_text, params):
    """POST /v1/jobs with a mesh part and a params part, multipart encoded here (the standard
    library has no encoder)."""
    boundary = uuid.uuid4().hex
    parts = [
        ("mesh", "dome.obj", "text/plain", obj_text.encode()),
        ("params", None, "application/json", json.dumps(params).encode()),
    ]
    body = b""
    for name, file_name, media_type, data in parts:
        disposition = f'form-data; name="{name}"' + (f'; filename="{file_name}"' if file_name else "")
        body += (f"--{boundary}\r\nContent-Disposition: {disposition}\r\n"
                 f"Content-Type: {media_type}\r\n\r\n").encode() + data + b"\r\n"
    body += f"--{boundary}--\r\n".encode()
    return api(server, "POST", "/v1/jobs", body, f"multipart/form-data; boundary={boundary}")


def drop_file(driver, zone, name, text, media_type):
    """Drops a file on `zone` the way a desktop drag does: dragover, then drop, with the file
    in the event's DataTransfer (WebDriver cannot drag from outside the page)."""
    driver.execute_script(
        """const [zone, name, text, type] = arguments;
        const transfer = new DataTransfer();
        transfer.items.add(new File([text], name, {type}));
        for (const kind of ['dragenter', 'dragover', 'drop']) {
          zone.dispatchEvent(new DragEvent(kind, {bubbles: true, cancelable: true, dataTransfer: transfer}));
        }""", zone, name, text, media_type)


def job_list(driver, server, page_size="20"):
    """The job list with the filter cleared: the page keeps its form between views, and an
    earlier test searches for a key no job has."""
    driver.get(server.url + "/#/jobs")
    visible(driver, "#jobs-key").clear()
    Select(driver.find_element(By.ID, "jobs-status")).select_by_value("")
    Select(driver.find_element(By.ID, "jobs-page-size")).select_by_value(page_size)
    driver.find_element(By.CSS_SELECTOR, "#jobs-filter button[type=submit]").click()


def wait(driver, seconds=30):
    # The page re-renders tables and legends as answers arrive, so an element read between two
    # renders may be stale; the next poll reads the new one.
    return WebDriverWait(driver, seconds, ignored_exceptions=[StaleElementReferenceException])


def visible(driver, css, seconds=30):
    return wait(driver, seconds).until(EC.visibility_of_element_located((By.CSS_SELECTOR, css)))


def area(driver, element):
    """The screenshot pixels of one element, scrolled into view (device pixels; the ratio is 1
    headless)."""
    box = driver.execute_script(
        "arguments[0].scrollIntoView({block: 'center'});"
        "const r = arguments[0].getBoundingClientRect(); return [r.left, r.top, r.right, r.bottom];", element)
    image = Image.open(io.BytesIO(driver.get_screenshot_as_png())).convert("RGB")
    return image.crop(tuple(round(v) for v in box))


def assert_no_console_errors(driver):
    """No error in the browser's log since the last look (reading the log empties it)."""
    errors = [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]
    assert not errors, errors


def distinct_colours(image):
    return len(set(image.getdata()))


def test_sign_in_check_submit_watch_and_inspect(server, browser, tmp_path):
    SHOTS.mkdir(parents=True, exist_ok=True)
    d = browser
    d.get(server.url + "/")
    visible(d, "#api-key").send_keys(server.key)
    d.find_element(By.CSS_SELECTOR, "#sign-in-form button[type=submit]").click()
    visible(d, "#view-new")
    triangles = visible(d, "#param-triangles_target")
    # The key lives in this tab's sessionStorage only, never in the URL or the DOM.
    assert server.key not in d.current_url
    assert d.execute_script("return localStorage.length") == 0
    assert d.execute_script("return sessionStorage.getItem('auxetic.api_key')") == server.key
    assert server.key not in d.page_source

    # The form carries the schema's default and range.
    assert triangles.get_attribute("value") == "2000"
    assert triangles.get_attribute("min") == "8"

    mesh = tmp_path / "dome.obj"
    mesh.write_text(dome_obj())
    d.find_element(By.ID, "mesh-file").send_keys(str(mesh))
    visible(d, "#file-chosen")

    # A field error from the server's problem+json appears next to its field. The browser
    # logs the deliberate 422 as a failed load; nothing else may be logged as an error.
    assert_no_console_errors(d)
    ratio = d.find_element(By.ID, "param-scale_ratio_max")
    ratio.clear()
    ratio.send_keys("2.5")
    d.find_element(By.ID, "check").click()
    error = visible(d, "#param-scale_ratio_max-error")
    assert "scale_ratio_max" in error.text
    for entry in d.get_log("browser"):
        if entry["level"] == "SEVERE":
            assert entry["source"] == "network" and "/v1/analyses" in entry["message"] \
                and "422" in entry["message"], entry
    d.find_element(By.ID, "reset-params").click()
    triangles.clear()
    triangles.send_keys("200")

    # Feasibility before submitting: the verdict in words and the coloured surface.
    d.find_element(By.ID, "check").click()
    verdict = visible(d, "#verdict")
    wait(d).until(lambda _: verdict.text.startswith("feasible, ratio "))
    assert re.fullmatch(r"feasible, ratio \d\.\d\d of 1\.8", verdict.text), verdict.text
    view = d.find_element(By.ID, "analysis-view")
    assert distinct_colours(area(d, view)) > 50, "the analysis canvas looks blank"

    d.find_element(By.ID, "submit").click()
    wait(d).until(lambda _: re.search(r"#/jobs/[0-9a-f-]{36}$", d.current_url))
    job_id = d.current_url.rsplit("/", 1)[1]
    notice = d.find_element(By.ID, "notice").text
    key = re.search(r"Idempotency-Key (\S+)\.", notice).group(1)
    wait(d, 180).until(lambda _: d.find_element(By.ID, "job-status").text in ("succeeded", "failed", "cancelled"))
    assert d.find_element(By.ID, "job-status").text == "succeeded", d.find_element(By.ID, "job-error").text
    # Every stage reached the end of its bar; the optimisation reports iterations.
    bars = d.find_elements(By.CSS_SELECTOR, "#stages progress")
    assert len(bars) == 10 and all(float(b.get_attribute("value")) == 1.0 for b in bars)
    assert d.find_element(By.CSS_SELECTOR, "#stages tr[data-stage=optimize_3d] td:nth-of-type(2)").text.isdigit()

    # The result: the deployed linkage rendered, the pattern drawn, the report, the downloads.
    visible(d, "#result")
    # What the deployment check proved is said on the page, as the job says it.
    job = api(server, "GET", f"/v1/jobs/{job_id}")
    verification = visible(d, "#job-verification")
    if job["verification"]["verified"]:
        assert verification.text.startswith("Verified: "), verification.text
    else:
        assert verification.text == job["verification"]["warning"], verification.text
    wait(d).until(lambda _: d.find_element(By.ID, "deployed-legend").text != "")
    deployed = d.find_element(By.ID, "deployed-view")
    assert distinct_colours(area(d, deployed)) > 50, "the deployed canvas looks blank"
    Select(d.find_element(By.ID, "colour-mode")).select_by_value("deviation")
    assert "simulated deviation" in d.find_element(By.ID, "deployed-legend").text
    # Scrubbing to the start of the deploy animation shows the flat rest state instead.
    scrub = d.find_element(By.ID, "scrub")
    deployed_pixels = area(d, deployed).tobytes()
    d.execute_script("arguments[0].value = 0; arguments[0].dispatchEvent(new Event('input'))", scrub)
    assert area(d, deployed).tobytes() != deployed_pixels
    d.execute_script("arguments[0].value = 1; arguments[0].dispatchEvent(new Event('input'))", scrub)
    assert area(d, deployed).tobytes() == deployed_pixels
    # Play runs the deploy animation from the start: the scrub moves through it and the view
    # changes, and at the end the button offers Play again with the deployed state shown.
    play = d.find_element(By.ID, "play")
    play.click()
    assert play.text == "Pause" and play.get_attribute("aria-pressed") == "true"
    fractions = set()
    wait(d, 60).until(lambda _: fractions.add(float(scrub.get_attribute("value"))) or play.text == "Play")
    assert any(0 < f < 1 for f in fractions), fractions
    assert play.get_attribute("aria-pressed") == "false"
    assert float(scrub.get_attribute("value")) == 1.0

    pattern = d.find_element(By.ID, "pattern")
    # 1:1 is true scale: the drawing is as wide in CSS pixels as its millimetres say (96 px to
    # 25.4 mm); the arrow keys pan it and + zooms by a quarter.
    d.find_element(By.ID, "zoom-true").click()
    assert d.find_element(By.ID, "zoom-level").text == "100%"
    width_mm, width_px = d.execute_script(
        "const s = document.querySelector('#pattern svg');"
        "return [parseFloat(s.getAttribute('width')), s.getBoundingClientRect().width];")
    assert abs(width_px - width_mm * 96 / 25.4) < 1.0, (width_mm, width_px)
    pattern.send_keys("+")
    assert d.find_element(By.ID, "zoom-level").text == "125%"
    # A small dome fits its box at 1:1; zoomed in until it overflows, the arrows pan it.
    for _ in range(12):
        if d.execute_script("return arguments[0].scrollWidth > arguments[0].clientWidth + 20", pattern):
            break
        d.find_element(By.ID, "zoom-in").click()
    left = d.execute_script("return arguments[0].scrollLeft", pattern)
    pattern.send_keys(Keys.ARROW_RIGHT)
    wait(d).until(lambda _: d.execute_script("return arguments[0].scrollLeft", pattern) > left)
    d.find_element(By.ID, "zoom-fit").click()
    paths = d.find_elements(By.CSS_SELECTOR, "#pattern svg g#cut path")
    assert paths, "the pattern has no cut paths"
    shot = area(d, pattern)
    dark = sum(1 for r, g, b in shot.getdata() if min(r, g, b) < 200)
    assert dark > 100, f"the pattern shows {dark} non-white pixels"
    # Hiding every layer leaves the pattern's area white.
    for layer in ("cut", "score", "engrave"):
        d.find_element(By.CSS_SELECTOR, f"[data-layer={layer}]").click()
    hidden = area(d, pattern)
    assert sum(1 for r, g, b in hidden.getdata() if min(r, g, b) < 200) < dark / 10
    for layer in ("cut", "score", "engrave"):
        d.find_element(By.CSS_SELECTOR, f"[data-layer={layer}]").click()

    report = d.find_element(By.ID, "report-body")
    assert "quality" in report.text and "timings s" in report.text
    downloads = d.find_elements(By.CSS_SELECTOR, "#downloads button")
    names = {b.text.removeprefix("Download ") for b in downloads}
    assert {"deployed.glb", "pattern.svg", "pattern.dxf", "linkage.json", "report.json", "target.obj"} <= names
    # A download click saves the artifact's very bytes (its sha256 is the job's).
    saved = tmp_path / "downloads"
    saved.mkdir()
    d.execute_cdp_cmd("Browser.setDownloadBehavior", {"behavior": "allow", "downloadPath": str(saved)})
    for name in ("pattern.svg", "report.json"):
        next(b for b in downloads if b.text == f"Download {name}").click()
        path = saved / name
        wait(d, 30).until(lambda _: path.exists() and not list(saved.glob("*.crdownload")))
        expected = next(a["sha256"] for a in job["artifacts"] if a["name"] == name)
        assert hashlib.sha256(path.read_bytes()).hexdigest() == expected, name

    d.set_window_size(1280, 2600)
    d.execute_script("window.scrollTo(0, 0)")
    d.save_screenshot(str(SHOTS / "workbench-result.png"))
    d.set_window_size(1280, 1000)

    # A reload keeps the sign-in and the job page.
    d.refresh()
    wait(d, 60).until(lambda _: d.find_element(By.ID, "job-status").text == "succeeded")
    visible(d, "#result")

    # The job list: status filter and search by idempotency key.
    d.get(server.url + "/#/jobs")
    visible(d, f"a[href='#/jobs/{job_id}']")
    Select(d.find_element(By.ID, "jobs-status")).select_by_value("failed")
    visible(d, "#jobs-empty")
    Select(d.find_element(By.ID, "jobs-status")).select_by_value("")
    d.find_element(By.ID, "jobs-key").send_keys(key)
    d.find_element(By.CSS_SELECTOR, "#jobs-filter button").click()
    visible(d, f"a[href='#/jobs/{job_id}']")
    assert len(d.find_elements(By.CSS_SELECTOR, "#jobs-table tbody tr")) == 1
    d.find_element(By.ID, "jobs-key").clear()
    d.find_element(By.ID, "jobs-key").send_keys("no-such-key")
    d.find_element(By.CSS_SELECTOR, "#jobs-filter button").click()
    visible(d, "#jobs-empty")

    # Delete, confirmed in the dialog.
    d.get(server.url + f"/#/jobs/{job_id}")
    wait(d, 60).until(lambda _: d.find_element(By.ID, "job-status").text == "succeeded")
    d.find_element(By.ID, "job-delete").click()
    wait(d).until(EC.alert_is_present()).accept()
    wait(d).until(lambda _: d.current_url.endswith("#/jobs"))
    wait(d).until(lambda _: not d.find_elements(By.CSS_SELECTOR, f"a[href='#/jobs/{job_id}']"))

    # Nothing went wrong in the console, and every request stayed on this machine.
    assert_no_console_errors(d)
    urls = []
    for entry in d.get_log("performance"):
        message = json.loads(entry["message"])["message"]
        if message["method"] == "Network.requestWillBeSent":
            urls.append(message["params"]["request"]["url"])
    assert urls, "no request was logged"
    for url in urls:
        parts = urllib.parse.urlsplit(url)
        # chrome: is the browser's own start page, served from inside the browser.
        assert parts.scheme in ("blob", "data", "chrome") or parts.hostname == "127.0.0.1", url
        assert server.key not in url


def test_a_running_job_is_cancelled_from_its_page(server, browser, tmp_path):
    d = browser
    d.get(server.url + "/#/new")
    visible(d, "#param-triangles_target").clear()
    d.find_element(By.ID, "param-triangles_target").send_keys("200")
    mesh = tmp_path / "dome.obj"
    mesh.write_text(dome_obj())
    d.find_element(By.ID, "mesh-file").send_keys(str(mesh))
    d.find_element(By.ID, "submit").click()
    wait(d).until(lambda _: re.search(r"#/jobs/[0-9a-f-]{36}$", d.current_url))
    wait(d, 60).until(lambda _: d.find_element(By.ID, "job-status").text == "running")
    d.find_element(By.ID, "job-cancel").click()
    wait(d, 60).until(lambda _: d.find_element(By.ID, "job-status").text == "cancelled")
    assert not d.find_element(By.ID, "job-cancel").is_enabled()
    assert_no_console_errors(d)


STENT = {"centreline_mm": [[0, 0, 0], [0.5, 0, 6], [1.5, 0, 12], [3, 0, 17.5]],
         "radius_mm": [1.5, 1.45, 1.4, 1.35], "ends": "straight"}


def test_a_dropped_stent_description_is_checked_designed_and_shown(server, browser):
    d = browser
    d.get(server.url + "/#/new")
    triangles = visible(d, "#param-triangles_target")
    triangles.clear()
    triangles.send_keys("300")
    # Dropped on the zone, not chosen: the page takes the file from the drop event.
    drop_file(d, d.find_element(By.ID, "drop"), "stent.json", json.dumps(STENT), "application/json")
    chosen = visible(d, "#file-chosen")
    assert chosen.text.startswith("Tube description: stent.json"), chosen.text

    d.find_element(By.ID, "check").click()
    verdict = visible(d, "#verdict")
    wait(d, 60).until(lambda _: verdict.text.startswith("feasible, ratio "))
    assert distinct_colours(area(d, d.find_element(By.ID, "analysis-view"))) > 50

    d.find_element(By.ID, "submit").click()
    wait(d).until(lambda _: re.search(r"#/jobs/[0-9a-f-]{36}$", d.current_url))
    job_id = d.current_url.rsplit("/", 1)[1]
    wait(d, 180).until(lambda _: d.find_element(By.ID, "job-status").text in ("succeeded", "failed", "cancelled"))
    assert d.find_element(By.ID, "job-status").text == "succeeded", d.find_element(By.ID, "job-error").text
    job = api(server, "GET", f"/v1/jobs/{job_id}")
    assert job["mesh"]["file_name"] == "stent.json"

    # The stent's deployment check ran from its crimped state; the page says what it proved as
    # plainly as the job does.
    verification = visible(d, "#job-verification")
    verified = job["verification"]["verified"]
    if verified:
        assert verification.text.startswith("Verified: "), verification.text
    else:
        assert verification.text == job["verification"]["warning"]
        assert verification.text.startswith("NOT VERIFIED")
    assert ("verified" if verified else "unverified") in verification.get_attribute("class").split()

    # The report's tube section is a table; the seams colour mode marks the seam vertices.
    visible(d, "#result")
    report = d.find_element(By.ID, "report-body")
    captions = [c.text for c in report.find_elements(By.TAG_NAME, "caption")]
    assert "tube" in captions, captions
    assert "rolled diameter mm" in report.text
    wait(d).until(lambda _: d.find_element(By.ID, "deployed-legend").text != "")
    Select(d.find_element(By.ID, "colour-mode")).select_by_value("seams")
    legend = d.find_element(By.ID, "deployed-legend").text
    seams = len(api(server, "GET", next(a["href"] for a in job["artifacts"] if a["name"] == "linkage.json"))["seams"])
    assert seams > 0 and f"({seams} seam pairs)" in legend, legend
    assert distinct_colours(area(d, d.find_element(By.ID, "deployed-view"))) > 50

    # The job list marks the design if it is not verified, and only then.
    job_list(d, server)
    row = visible(d, f"a[href='#/jobs/{job_id}']").find_element(By.XPATH, "./ancestor::tr")
    assert ("not verified" in row.text) == (not verified), row.text
    assert_no_console_errors(d)


def test_the_job_list_pages_with_its_cursor(server, browser):
    # Eleven more jobs than a page of ten, made through the API and cancelled at once so the
    # worker does not spend the test on them.
    made = []
    for _ in range(11):
        job = submit_job(server, dome_obj(rings=2), {"triangles_target": 50})
        api(server, "POST", f"/v1/jobs/{job['id']}/cancel")
        made.append(job["id"])
    d = browser
    job_list(d, server, page_size="10")

    def shown():
        return [a.get_attribute("href").rsplit("/", 1)[1]
                for a in d.find_elements(By.CSS_SELECTOR, "#jobs-table tbody a")]

    wait(d).until(lambda _: len(shown()) == 10)
    first = shown()
    # Newest first: the page starts with the last job made.
    assert first[0] == made[-1] and first == list(reversed(made))[:10]
    assert not d.find_element(By.ID, "jobs-first").is_enabled()
    assert d.find_element(By.ID, "jobs-next").is_enabled()

    d.find_element(By.ID, "jobs-next").click()
    wait(d).until(lambda _: shown() and shown()[0] not in first)
    second = shown()
    assert made[0] in second and not set(second) & set(first)
    assert d.find_element(By.ID, "jobs-page").text == "Page 2"
    assert d.find_element(By.ID, "jobs-first").is_enabled()

    d.find_element(By.ID, "jobs-first").click()
    wait(d).until(lambda _: shown() == first)
    assert d.find_element(By.ID, "jobs-page").text == "Page 1"
    assert_no_console_errors(d)


def test_an_infeasible_surface_is_explained_before_submitting(server, browser, tmp_path):
    # A hemisphere must grow twice as much at its rim as at its pole, more than the linkage's
    # factor of 1.8: the verdict says so in words and the surface shows where.
    d = browser
    d.get(server.url + "/#/new")
    visible(d, "#param-triangles_target")
    mesh = tmp_path / "hemisphere.obj"
    mesh.write_text(cap_obj(angle_deg=90.0, rings=10))
    d.find_element(By.ID, "mesh-file").send_keys(str(mesh))
    d.find_element(By.ID, "check").click()
    verdict = visible(d, "#verdict")
    wait(d, 60).until(lambda _: verdict.text.startswith("infeasible"))
    grow = re.match(r"infeasible: here it must grow (\d\.\d)x", verdict.text)
    assert grow and 1.8 < float(grow.group(1)) <= 2.1, verdict.text
    assert "infeasible" in verdict.get_attribute("class")
    assert distinct_colours(area(d, d.find_element(By.ID, "analysis-view"))) > 50
    assert_no_console_errors(d)
