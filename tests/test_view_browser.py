"""``irujax view`` in a real browser: headless Chromium driven by Selenium, offline.

Needs the distribution's Chromium and its driver (Debian: ``apt-get install -y chromium
chromium-driver``) and ``pip install selenium``; skipped without them. Every page is opened
from a ``file://`` URL with the network switched off through the DevTools protocol, so a
page that fetched anything would fail to load it and log the error.

Checks: the page loads with no console errors and no resource requests; the element count
shown equals the GeoJSON's; the class toggles hide and show exactly that class's elements;
a click on an element shows its properties; pan and zoom keep the map under the cursor; a
map of thousands of elements loads and redraws quickly; the demo's own view.html opens.
"""

import json
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
import shapely

from irujax import changes, view
from irujax.export import read_geojson
from irujax.types import CLASS_NAMES, MAP_CLASSES, MapElement, VectorMap
from tests.test_diff import edited, intersection
from tests.test_view import GRID, random_map, write_map_dir

pytestmark = pytest.mark.slow

CHROMIUM = os.environ.get("IRUJAX_CHROMIUM") or shutil.which("chromium") or shutil.which(
    "chromium-browser")
CHROMEDRIVER = os.environ.get("IRUJAX_CHROMEDRIVER") or shutil.which("chromedriver")
webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed")
if CHROMIUM is None or CHROMEDRIVER is None:
    pytest.skip("no chromium / chromedriver (apt-get install -y chromium chromium-driver)",
                allow_module_level=True)

from selenium.webdriver.common.action_chains import ActionChains  # noqa: E402
from selenium.webdriver.common.by import By  # noqa: E402


@pytest.fixture(scope="module")
def driver():
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              "--window-size=1400,900", "--disable-extensions"):  # fmt: skip
        opts.add_argument(a)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    d = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    d.execute_cdp_cmd("Network.enable", {})
    d.execute_cdp_cmd("Network.emulateNetworkConditions", {
        "offline": True, "latency": 0, "downloadThroughput": -1, "uploadThroughput": -1})
    yield d
    d.quit()


def open_page(driver, html: Path) -> list[dict]:
    """Loads ``html``; returns the console messages logged while loading."""
    driver.get_log("browser")  # drop what earlier pages logged
    driver.get(html.resolve().as_uri())
    assert driver.execute_script("return document.body.getAttribute('data-ready')") == "1"
    return driver.get_log("browser")


def assert_clean(driver, logs):
    errors = [m for m in logs if m["level"] in ("SEVERE", "WARNING")]
    assert errors == [], errors
    assert driver.execute_script("return performance.getEntriesByType('resource').length") == 0


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    """A random map with the hand-edited intersection's elements, and its older version as a
    reference layer."""
    rng = np.random.default_rng(7)
    root = tmp_path_factory.mktemp("view")
    new = VectorMap(list(edited().elements) + list(random_map(rng, n=30).elements))
    write_map_dir(root / "map", new, rng=rng)
    html = root / "view.html"
    view.write_view(html, root / "map", [view.Reference("old", intersection(), "old.geojson")])
    return html, json.loads((root / "map" / "map.geojson").read_text())


def map_paths(driver, cls: str | None = None):
    sel = "#map-layer path.el" + (f'[data-cls="{cls}"]' if cls else "")
    return driver.find_elements(By.CSS_SELECTOR, sel)


def test_loads_offline_with_no_console_errors_and_shows_the_count(driver, page):
    html, gj = page
    assert_clean(driver, open_page(driver, html))
    n = len(gj["features"])
    count = driver.find_element(By.ID, "count")
    assert count.text == f"{n} elements" and int(count.get_attribute("data-count")) == n
    assert len(map_paths(driver)) == n
    for c in MAP_CLASSES:
        name = CLASS_NAMES[c]
        expected = sum(f["properties"]["class"] == name for f in gj["features"])
        assert len(map_paths(driver, name)) == expected
    base = driver.find_element(By.ID, "base")
    assert base.get_attribute("href").startswith("data:image/png;base64,")
    assert driver.find_element(By.ID, "camera").get_attribute("naturalWidth") == "32"
    assert len(driver.find_elements(By.CSS_SELECTOR, "#rings circle")) == 6


def test_class_toggles_hide_and_show_exactly_that_class(driver, page):
    html, _ = page
    open_page(driver, html)
    ref_sel = "#references path.el[data-cls='{}']"
    for c in MAP_CLASSES:
        name = CLASS_NAMES[c]
        box = driver.find_element(By.ID, f"toggle-{name}")
        box.click()
        assert not box.is_selected()
        for other in MAP_CLASSES:
            shown = {p.is_displayed() for p in map_paths(driver, CLASS_NAMES[other])}
            shown |= {p.is_displayed() for p in driver.find_elements(
                By.CSS_SELECTOR, ref_sel.format(CLASS_NAMES[other]))}
            assert shown == {other != c}, (name, CLASS_NAMES[other])
        box.click()
        assert all(p.is_displayed() for p in map_paths(driver))


def click_element(driver, layer: int, i: int):
    x, y = driver.execute_script(f"return window.irujaxView.screenPoint({layer}, {i})")
    body = driver.find_element(By.TAG_NAME, "body")
    r = body.rect
    ActionChains(driver).move_to_element_with_offset(
        body, int(round(x - r["x"] - r["width"] / 2)), int(round(y - r["y"] - r["height"] / 2))
    ).click().perform()


def props(driver) -> dict[str, str]:
    rows = driver.find_elements(By.CSS_SELECTOR, "#props-table tr")
    return {r.get_attribute("data-key"): r.find_element(By.TAG_NAME, "td").text for r in rows}


def test_click_shows_the_elements_properties(driver, page):
    html, gj = page
    open_page(driver, html)
    feats = gj["features"]
    new = read_geojson(html.parent / "map" / "map.geojson")
    diff = changes.diff_maps(intersection(), new, params=view._diff_params(GRID))
    # the stop line s3 (a repainted crossing) and the moved crossing c1 of the edited map
    for eid in ("s3", "c1", "d5"):
        (i,) = [k for k, f in enumerate(feats) if f["properties"]["element_id"] == eid]
        p = feats[i]["properties"]
        click_element(driver, 0, i)
        shown = props(driver)
        assert shown["id"] == eid and shown["class"] == p["class"], shown
        assert shown["confidence"] == f"{p['confidence']:.3f}"
        assert shown["frames"] == str(p["frames_used"]) and shown["source"] == p["source"]
        g = shapely.geometry.shape(feats[i]["geometry"])
        if p["class"] == "ped_crossing":
            assert shown["area"] == f"{g.area:.2f} m\u00b2"
        else:
            assert shown["length"] == f"{g.length:.2f} m"
        # the change diff_maps finds for it, in the older map's words
        (c,) = [c for c in diff.changes if c.new_index == i] or [None]
        assert shown["diff:old"].startswith(
            "unchanged" if c is None else view._REF_LABELS["old"][c.kind]), shown
    # Escape clears the selection
    ActionChains(driver).send_keys("\ue00c").perform()
    assert driver.find_elements(By.CSS_SELECTOR, "#props-table") == []


def test_zoom_keeps_the_point_under_the_cursor_and_drag_pans(driver, page):
    html, _ = page
    open_page(driver, html)
    before = driver.execute_script("return Object.assign({}, window.irujaxView.view)")
    driver.execute_script("window.irujaxView.zoomAt(2.5, 300, 200); window.irujaxView.commit()")
    after = driver.execute_script("return Object.assign({}, window.irujaxView.view)")
    assert after["s"] == pytest.approx(2.5 * before["s"])
    for k in ("tx", "ty"):  # the map point at (300, 200) stays there
        c = 300 if k == "tx" else 200
        assert (c - after[k]) / after["s"] == pytest.approx((c - before[k]) / before["s"])
    svg = driver.find_element(By.ID, "bev")
    ActionChains(driver).move_to_element(svg).click_and_hold().move_by_offset(60, -40) \
        .release().perform()
    moved = driver.execute_script("return Object.assign({}, window.irujaxView.view)")
    assert moved["tx"] - after["tx"] == pytest.approx(60, abs=1)
    assert moved["ty"] - after["ty"] == pytest.approx(-40, abs=1)


def test_thousands_of_elements_load_and_redraw_quickly(driver, tmp_path):
    """5000 elements: the page is ready in a few seconds and a zoom redraw takes well under a
    frame budget of 100 ms (the numbers are in BENCHMARKS.md)."""
    rng = np.random.default_rng(3)
    els = []
    for k in range(5000):
        c = rng.uniform([12.0, -28.0], [68.0, 28.0])
        pts = c + np.cumsum(rng.normal(0.0, 0.4, (8, 2)), axis=0)
        els.append(MapElement(MAP_CLASSES[k % 2], pts, confidence=0.5, source="fusion",
                              frames_used=3, element_id=f"e{k}"))  # fmt: skip
    write_map_dir(tmp_path / "big", VectorMap(els))
    html = tmp_path / "big.html"
    view.write_view(html, tmp_path / "big")
    t = time.perf_counter()
    logs = open_page(driver, html)
    load_s = time.perf_counter() - t
    assert_clean(driver, logs)
    assert driver.find_element(By.ID, "count").text == "5000 elements"
    frame_ms = driver.execute_async_script("""
        const done = arguments[arguments.length - 1];
        const v = window.irujaxView; let n = 0; const times = [];
        let last = performance.now();
        function step(now) {
          times.push(now - last); last = now;
          v.zoomAt(n % 20 < 10 ? 1.1 : 1 / 1.1, 400, 300);
          if (++n < 40) requestAnimationFrame(step);
          else done(times.slice(1).reduce((a, b) => a + b, 0) / (times.length - 1));
        }
        requestAnimationFrame(step);
    """)
    print(f"5000 elements: ready in {load_s:.2f} s, {frame_ms:.1f} ms per zoom frame")
    assert load_s < 10.0
    assert frame_ms < 100.0


SHIPPED = all((Path(__file__).resolve().parents[1] / "irujax" / "checkpoints" / b / "meta.json")
              .is_file() for b in ("camera", "bev"))  # fmt: skip


@pytest.mark.skipif(not SHIPPED, reason="no shipped checkpoints in this checkout")
def test_the_demos_view_opens_offline(driver, tmp_path):
    from irujax.cli import main

    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--frames", "3", "--image-size", "640x360",
                 "--quiet"]) == 0  # fmt: skip
    html = out / "map" / "view.html"
    assert_clean(driver, open_page(driver, html))
    n = len(json.loads((out / "map" / "map.geojson").read_text())["features"])
    assert driver.find_element(By.ID, "count").text == f"{n} elements"
    assert len(map_paths(driver)) == n
    # the sequence's ground truth is the second layer, with the diff's counts shown
    assert driver.find_elements(By.ID, "toggle-ref-0")
    assert driver.find_element(By.CSS_SELECTOR, "#diffs table[data-ref='gt']").is_displayed()
