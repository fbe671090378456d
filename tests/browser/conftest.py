"""Keeps what the browser showed when a workbench test failed: a screenshot and the page's
HTML next to the test's temporary files, named in the failure's report, so a failure on CI can
be looked at rather than guessed at."""

import pathlib
import tempfile

import pytest


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    driver = item.funcargs.get("browser")
    if report.when != "call" or not report.failed or driver is None:
        return
    folder = pathlib.Path(tempfile.gettempdir()) / "workbench-failures"
    folder.mkdir(exist_ok=True)
    shot = folder / f"{item.name}.png"
    html = folder / f"{item.name}.html"
    try:
        driver.save_screenshot(str(shot))
        html.write_text(driver.page_source)
        report.sections.append(("browser", f"url {driver.current_url}\nscreenshot {shot}\npage {html}"))
    except Exception as e:  # the browser may be what failed
        report.sections.append(("browser", f"no screenshot: {e}"))
