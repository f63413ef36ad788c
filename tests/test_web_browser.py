"""The viewer's page in a real browser: headless Chromium (Debian's `chromium` and
`chromium-driver`) driven by selenium, on a real uvicorn server on 127.0.0.1.

Skipped with the reason when Chromium is missing here; with CI set it fails instead, so
that CI never passes without having run it (.ci/run installs both).
"""

import os
import shutil
import time

import pytest

import skyroute.pipeline as pipeline
from fakes import FakeSegmenter, loop_city, unsure_on_short_way
from skyroute.io.frames import MapFrame
from skyroute.web.app import create_app
from skyroute.web.server import running
from skyroute.web.viewer import Viewer

#: Chromium without a sandbox (root in a container), GPU, QUIC or any call home.
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--window-size=1100,760")


def browser_or_skip() -> tuple[str, str]:
    """Paths of chromium and chromedriver; skip (or, with CI set, fail) without them."""
    missing = []
    try:
        import selenium  # noqa: F401
    except ImportError:
        missing.append("selenium (the test extra)")
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    missing += [name for name, path in (("chromium", chromium), ("chromedriver", driver))
                if path is None]
    if missing:
        why = (f"the browser test needs {', '.join(missing)}: "
               "apt-get install chromium chromium-driver")
        if os.environ.get("CI"):
            pytest.fail(f"CI is set but {why}")
        pytest.skip(why)
    return chromium, driver


@pytest.fixture(scope="module")
def page_url():
    _, img = loop_city()
    models = pipeline.Models(segmenter=FakeSegmenter(unsure_on_short_way()))
    perception = pipeline.perceive(img, inpainter="telea", samples=8, seed=3,
                                   keep_samples=True, models=models)
    viewer = Viewer({"inpaint": perception}, frame=MapFrame.local(64, 0.5),
                    metres_per_pixel=0.5, image_name="city.png")
    with running(create_app(viewer)) as url:
        yield url


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    chromium, driver = browser_or_skip()
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for flag in CHROMIUM_FLAGS:
        options.add_argument(flag)
    options.add_argument(f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}")
    drv = webdriver.Chrome(service=Service(executable_path=driver), options=options)
    drv.set_page_load_timeout(30)
    yield drv
    drv.quit()


def wait_for(drv, script: str, timeout: float = 15.0):
    """Wait until a JavaScript expression is truthy; its value."""
    deadline = time.monotonic() + timeout
    while True:
        value = drv.execute_script("return " + script)
        if value:
            return value
        if time.monotonic() > deadline:
            state = drv.execute_script("return [document.body.dataset.routeState, "
                                       "document.getElementById('error').textContent]")
            raise AssertionError(f"timed out waiting for {script!r}; page state {state}")
        time.sleep(0.05)


def click_cell(drv, cell):
    """A real mouse click on the map where the pixel `cell` is drawn."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    el = drv.find_element(By.ID, "map")
    p = drv.execute_script("return window.skyrouteView.containerPoint(arguments[0])", cell)
    size = el.size
    ActionChains(drv).move_to_element_with_offset(
        el, int(p["x"] - size["width"] / 2), int(p["y"] - size["height"] / 2)).click().perform()


def open_page(drv, url: str) -> None:
    """Load the page afresh (a change of #hash alone would not reload it)."""
    drv.get("about:blank")
    drv.get(url)


def route_shown(drv):
    return drv.execute_script(
        "const p = document.querySelector('path.route');"
        "return [document.body.dataset.routes, p && p.getAttribute('d'),"
        " document.getElementById('r-length').textContent]")


def test_click_two_points_then_move_the_slider(browser, page_url):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    open_page(browser, page_url)
    wait_for(browser, "document.body.dataset.routeState === 'idle'")
    assert browser.execute_script("return typeof L") == "object"
    assert wait_for(browser, "document.querySelector('img.layer-photo')"
                             " && document.querySelector('img.layer-photo').naturalWidth") == 64
    assert "–" in route_shown(browser)[2]

    click_cell(browser, (12, 30))
    wait_for(browser, "document.querySelector('.end.start')")
    click_cell(browser, (52, 52))
    wait_for(browser, "document.body.dataset.routes === '1'")
    _, cautious_d, cautious_len = route_shown(browser)
    assert cautious_d and " m (" in cautious_len
    assert browser.execute_script("return window.skyrouteView.state.goal") == [52, 52]
    from skyroute.pipeline import DEFAULT_LAMBDA

    href = browser.find_element(By.CSS_SELECTOR, "#downloads a").get_attribute("href")
    assert f"lam={DEFAULT_LAMBDA:g}&" in href

    slider = browser.find_element(By.ID, "lam")
    ActionChains(browser).click_and_hold(slider).move_by_offset(
        -slider.size["width"], 0).release().perform()
    wait_for(browser, "document.getElementById('lam-value').textContent === '0'")
    wait_for(browser, "document.body.dataset.routeState === 'ok' && "
                      "window.skyrouteView.state.lam === 0 && "
                      "document.querySelector('path.route').getAttribute('d') !== "
                      f"{cautious_d!r}")
    _, bold_d, bold_len = route_shown(browser)
    assert bold_d != cautious_d
    assert float(bold_len.split()[0]) < float(cautious_len.split()[0])  # the short way
    assert "lam=0" in browser.current_url  # the state is in the URL's #hash

    resources = browser.execute_script(
        "return performance.getEntriesByType('resource').map(e => e.name)")
    assert resources and all(r.startswith(page_url) for r in resources), resources


def test_dragging_the_goal_marker_replans(browser, page_url):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    open_page(browser, page_url + "#start=12,30&goal=52,52&lam=0")
    wait_for(browser, "document.body.dataset.routes === '1'")
    before = route_shown(browser)[1]
    goal = browser.find_element(By.CSS_SELECTOR, ".end.goal")
    a = browser.execute_script("return window.skyrouteView.containerPoint([52, 52])")
    b = browser.execute_script("return window.skyrouteView.containerPoint([52, 20])")
    ActionChains(browser).click_and_hold(goal).move_by_offset(
        int((b["x"] - a["x"]) / 2), 0).move_by_offset(
        int((b["x"] - a["x"]) / 2), 0).release().perform()
    wait_for(browser, "document.body.dataset.routes === '2'")
    goal_cell = browser.execute_script("return window.skyrouteView.state.goal")
    assert goal_cell[0] == 52 and abs(goal_cell[1] - 20) <= 1
    assert route_shown(browser)[1] != before


def test_the_page_shows_the_servers_notes_and_errors(browser, page_url):
    open_page(browser, page_url + "#start=12,30&goal=19,22&lam=0")  # goal on the building
    wait_for(browser, "document.body.dataset.routes === '1'")
    assert "not navigable" in browser.execute_script(
        "return document.getElementById('notes').textContent")
    open_page(browser, page_url + "#start=12,30&goal=99,22&lam=0")  # off the photo
    wait_for(browser, "document.body.dataset.routeState === 'error'")
    assert "outside the image" in browser.execute_script(
        "return document.getElementById('error').textContent")
    assert browser.execute_script("return document.querySelector('path.route')") is None


def drag_over(drv, cells):
    """A real mouse drag on the map through the pixels `cells`."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    el = drv.find_element(By.ID, "map")
    size = el.size
    pts = [drv.execute_script("return window.skyrouteView.containerPoint(arguments[0])", c)
           for c in cells]
    chain = ActionChains(drv).move_to_element_with_offset(
        el, int(pts[0]["x"] - size["width"] / 2), int(pts[0]["y"] - size["height"] / 2))
    chain = chain.click_and_hold()
    for a, b in zip(pts, pts[1:], strict=False):
        chain = chain.move_by_offset(int(b["x"] - a["x"]), int(b["y"] - a["y"]))
    chain.release().perform()


def fetch_text(drv, url):
    return drv.execute_async_script(
        "const done = arguments[arguments.length - 1];"
        "fetch(arguments[0]).then(r => r.text()).then(done, e => done('failed: ' + e));", url)


def test_the_brush_paints_cells_the_route_and_downloads_follow(browser, page_url):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    open_page(browser, page_url + "#start=12,30&goal=52,52&lam=0")
    wait_for(browser, "document.body.dataset.routes === '1'")
    _, short_d, short_len = route_shown(browser)
    csv_href = browser.find_element(By.CSS_SELECTOR, "#downloads a[data-name='route.csv']") \
        .get_attribute("href")
    short_csv = fetch_text(browser, csv_href)

    browser.find_element(By.ID, "brush").click()
    Select(browser.find_element(By.ID, "brush-class")).select_by_value("water")
    drag_over(browser, [(8, 40), (11, 40), (14, 40), (17, 40)])  # across the top road
    wait_for(browser, "document.body.dataset.routes === '2'")
    assert int(browser.execute_script("return document.body.dataset.generation")) == 1
    painted = browser.execute_script("return window.skyrouteView.state.observed")
    assert painted >= 10
    assert "painted" in browser.find_element(By.ID, "observed-count").text
    _, long_d, long_len = route_shown(browser)
    assert long_d != short_d and float(long_len.split()[0]) > float(short_len.split()[0])
    assert browser.execute_script("return document.querySelector('img.layer-observed')"
                                  " !== null")  # the layer is shown
    long_csv = fetch_text(browser, csv_href)  # the same link now gives the new route
    assert long_csv != short_csv and len(long_csv.splitlines()) > len(short_csv.splitlines())

    browser.find_element(By.ID, "reset-observed").click()
    wait_for(browser, "document.body.dataset.routes === '3'")
    assert route_shown(browser)[1] == short_d
    assert fetch_text(browser, csv_href) == short_csv
    assert browser.find_element(By.ID, "observed-count").text == "none painted"
