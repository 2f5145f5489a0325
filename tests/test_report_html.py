"""report.html opened in a real browser: headless Chromium (Debian's `chromium`, which
.ci/run installs) with the network cut off, driven over the DevTools protocol.

The page must draw the mesh (the canvas is not blank), log no error, make no request
beyond the file itself, list one row per plate of the dictionary (read here from the
manifest), show the plate of a clicked table row in the view (the view changes), and
pick the element under a real mouse click on the canvas by its id buffer.

    python tests/test_report_html.py OUT/report.html docs/report-NAME [PLATE]
writes the screenshots of docs/report-*.png for a report (`main`).
"""
from __future__ import annotations

import base64
import importlib.util
import io
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
WINDOW = (1300, 1100)
FLAGS = [
    "--headless=new", "--no-sandbox", "--disable-gpu-sandbox", "--use-gl=angle", "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader", "--host-resolver-rules=MAP * ~NOTFOUND", "--proxy-server=127.0.0.1:9",
    "--no-first-run", "--no-default-browser-check", "--disable-extensions", "--disable-background-networking",
    "--remote-allow-origins=*", f"--window-size={WINDOW[0]},{WINDOW[1]}", "--remote-debugging-port=0",
]
LOCAL_SCHEMES = ("file:", "data:", "blob:", "about:", "chrome-error:")


class Browser:
    """One headless Chromium and one page, spoken to over the DevTools protocol."""

    def __init__(self, profile: Path):
        import websocket

        self.process = subprocess.Popen([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", "about:blank"],
                                        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        port = self._port()
        deadline = time.monotonic() + 30
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5) as r:
                    pages = [t for t in json.load(r) if t.get("type") == "page"]
                if pages:
                    break
            except OSError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError("chromium opened no page")
            time.sleep(0.2)
        self.ws = websocket.create_connection(pages[0]["webSocketDebuggerUrl"], timeout=120, suppress_origin=True)
        self.next_id = 0
        self.events: list[dict] = []
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.call(f"{domain}.enable")
        self.call("Network.emulateNetworkConditions", offline=True, latency=0, downloadThroughput=-1,
                  uploadThroughput=-1)

    def _port(self) -> int:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            line = self.process.stderr.readline()
            m = re.search(r"DevTools listening on ws://[^:]+:(\d+)/", line)
            if m:
                return int(m.group(1))
            if not line and self.process.poll() is not None:
                break
        raise RuntimeError("chromium did not start its DevTools endpoint")

    def call(self, method: str, **params) -> dict:
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            message = json.loads(self.ws.recv())
            if message.get("id") == self.next_id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message.get("result", {})
            if "method" in message:
                self.events.append(message)

    def evaluate(self, expression: str):
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression}: {result['exceptionDetails']}")
        return result["result"].get("value")

    def wait_for(self, expression: str, timeout: float = 90.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = self.evaluate(expression)
            if value:
                return value
            time.sleep(0.1)
        raise AssertionError(f"timed out waiting for {expression}")

    def open(self, path: Path) -> None:
        self.call("Page.navigate", url=path.resolve().as_uri())
        self.wait_for("document.readyState === 'complete'")

    def click(self, x: float, y: float) -> None:
        """A real left click at viewport point (x, y): press and release."""
        for kind in ("mouseMoved", "mousePressed", "mouseReleased"):
            self.call("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left" if kind != "mouseMoved" else "none",
                      buttons=1 if kind == "mousePressed" else 0, clickCount=1)

    def rect(self, selector: str) -> dict:
        """The element's box in viewport coordinates, after scrolling it into view."""
        return self.evaluate(f"(() => {{ const e = document.querySelector({json.dumps(selector)});"
                             "e.scrollIntoView({block: 'center'}); const r = e.getBoundingClientRect();"
                             "return {x: r.left, y: r.top, width: r.width, height: r.height,"
                             " page_x: r.left + window.scrollX, page_y: r.top + window.scrollY}; })()")

    def screenshot(self, clip: dict | None = None) -> bytes:
        """A PNG of the page; `clip`: a `rect()` (or x, y in the page), that part only."""
        params = {"format": "png"}
        if clip:
            params["clip"] = {"x": clip.get("page_x", clip["x"]), "y": clip.get("page_y", clip["y"]),
                              "width": clip["width"], "height": clip["height"], "scale": 1}
        return base64.b64decode(self.call("Page.captureScreenshot", **params)["data"])

    def problems(self) -> list[str]:
        """Console errors, uncaught exceptions and any request that left the machine."""
        out = []
        for event in self.events:
            method, params = event["method"], event.get("params", {})
            if method == "Runtime.consoleAPICalled" and params.get("type") in ("error", "assert"):
                out.append(f"console.{params['type']}: {params.get('args')}")
            elif method == "Runtime.exceptionThrown":
                out.append(f"exception: {params.get('exceptionDetails')}")
            elif method == "Log.entryAdded" and params.get("entry", {}).get("level") == "error":
                out.append(f"log: {params['entry'].get('text')} {params['entry'].get('url', '')}")
            elif method == "Network.requestWillBeSent":
                url = params.get("request", {}).get("url", "")
                if not url.startswith(LOCAL_SCHEMES):
                    out.append(f"network request: {url}")
        return out

    def close(self) -> None:
        try:
            self.ws.close()
        finally:
            self.process.terminate()
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()


def pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.float64)


def next_frames(browser: Browser) -> None:
    """Wait for two animation frames: the view draws what changed on the next."""
    browser.evaluate("new Promise((ok) => requestAnimationFrame(() => requestAnimationFrame(ok)))")


def canvas_shot(browser: Browser) -> np.ndarray:
    box = browser.rect("#view")
    next_frames(browser)
    return pixels(browser.screenshot(box))


# ----------------------------------------------------------------------------- tests
needs_browser = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (.ci/run installs it)")


@pytest.fixture(scope="module")
def fixture_run(tmp_path_factory):
    """`shipcad run` on the bundled deck panel: its folder."""
    out = tmp_path_factory.mktemp("report") / "deck"
    run = subprocess.run([sys.executable, "-m", "shipcad", "run", str(ROOT / "fixtures" / "deck_panel.json"),
                          "-o", str(out), "-q"], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert run.returncode in (0, 3), run.stderr
    assert (out / "report.html").is_file()
    return out


@pytest.fixture(scope="module")
def page(fixture_run, tmp_path_factory):
    pytest.importorskip("websocket", reason="websocket-client is in the test extras")
    if CHROMIUM is None:
        pytest.skip("chromium is not installed (.ci/run installs it)")
    browser = Browser(tmp_path_factory.mktemp("chromium-profile"))
    try:
        browser.open(fixture_run / "report.html")
        browser.wait_for("window.shipcad && (window.shipcad.ready || window.shipcad.error)")
        yield browser
    finally:
        browser.close()


def dictionary_plates(folder: Path) -> set[int]:
    """The plates of the dictionary as the manifest's faces name them."""
    manifest = json.loads((folder / "manifest.json").read_text())
    return {s["id"] for f in manifest["faces"] for s in f["sources"] if s["kind"] == "plate"}


@needs_browser
def test_the_view_is_drawn_without_errors_or_network(page):
    assert page.evaluate("window.shipcad.error") is None
    shot = canvas_shot(page)
    assert shot.shape[0] > 300 and shot.shape[1] > 400
    grey = shot.mean(axis=2)
    assert grey.std() > 20, f"the canvas looks blank (pixel standard deviation {grey.std():.1f})"
    assert (grey < 200).mean() > 0.05, "hardly anything drawn on the canvas"
    assert page.problems() == []


@needs_browser
def test_the_table_has_a_row_per_plate_of_the_dictionary(page, fixture_run):
    rows = page.evaluate("Array.from(document.querySelectorAll('table.plates tbody tr')).map(r => Number(r.dataset.plate))")
    assert sorted(rows) == sorted(dictionary_plates(fixture_run))
    report = json.loads((fixture_run / "report.json").read_text())
    elements = page.evaluate("Array.from(document.querySelectorAll('table.plates tbody tr'))"
                             ".reduce((s, r) => s + Number(r.cells[3].textContent.replace(/,/g, '')), 0)")
    assert elements == report["counts"]["quads"] + report["counts"]["trias"]


@needs_browser
def test_clicking_a_row_shows_the_plate_in_the_view(page, fixture_run):
    before = canvas_shot(page)
    camera = page.evaluate("window.shipcad.camera()")
    report = json.loads((fixture_run / "report.json").read_text())
    smallest = min((v["n_elements"], k) for k, v in report["scores"]["per_group"].items() if k.startswith("plate:"))
    plate = int(smallest[1].split(":")[1])
    box = page.rect(f'table.plates tr[data-plate="{plate}"]')
    page.click(box["x"] + 20, box["y"] + box["height"] / 2)
    page.wait_for("window.shipcad.selected().groups !== null")
    groups = page.evaluate("window.shipcad.selected().groups")
    names = page.evaluate("window.shipcad.groups = JSON.parse(document.getElementById('shipcad-data').textContent)"
                          ".groups.map(g => g.name)")
    assert f"plate:{plate}" in [names[g] for g in groups]
    assert page.evaluate("window.shipcad.camera()") != camera
    after = canvas_shot(page)
    changed = (np.abs(after - before).max(axis=2) > 30).mean()
    assert changed > 0.05, f"the view hardly changed ({100 * changed:.1f}% of its pixels)"
    assert "plate " + str(plate) in page.evaluate("document.getElementById('info').textContent")
    assert page.problems() == []


@needs_browser
def test_a_click_on_the_canvas_picks_the_element_under_it(page):
    page.evaluate("document.getElementById('reset-view').click()")
    box = page.rect("#view")
    page.wait_for("window.shipcad.selected().groups === null")
    # a whole pixel near the centre (a click lands on whole pixels), the element the id
    # buffer has there as the page's own handler maps a click, then a real click there
    x, y = int(box["x"] + box["width"] / 2), int(box["y"] + box["height"] / 2)
    expected = page.evaluate(
        f"(() => {{ const c = document.getElementById('view'), r = c.getBoundingClientRect();"
        f" return window.shipcad.pickAt(({x} - r.left) * c.width / r.width, ({y} - r.top) * c.height / r.height); }})()")
    assert expected is not None, "nothing drawn at the centre of the canvas"
    page.click(x, y)
    page.wait_for("window.shipcad.selected().element !== null")
    assert page.evaluate("window.shipcad.selected().element") == expected
    info = page.evaluate("document.getElementById('info').textContent")
    assert info.startswith(f"element {expected + 1} ") and "plate " in info and "eta" in info
    assert page.problems() == []


@needs_browser
def test_every_colour_mode_draws_with_its_legend(page):
    page.evaluate("document.getElementById('reset-view').click()")
    modes = page.evaluate("Array.from(document.querySelectorAll('#colour-by option')).map(o => o.value)")
    assert {"source", "kind", "thickness", "material", "eta", "aspect", "deviation", "violations"} <= set(modes)
    shots = {}
    for mode in modes:
        page.evaluate(f"(() => {{ const s = document.getElementById('colour-by'); s.value = {json.dumps(mode)};"
                      "s.dispatchEvent(new Event('change')); })()")
        shots[mode] = canvas_shot(page)
        assert page.evaluate("document.getElementById('legend').textContent.length") > 0, mode
    assert (np.abs(shots["eta"] - shots["source"]).max(axis=2) > 30).mean() > 0.02, "eta draws as source plate does"
    assert page.problems() == []


@needs_browser
def test_show_moves_the_view_to_a_worst_element_and_a_repair_marker(page):
    page.evaluate("document.getElementById('reset-view').click()")
    camera = page.evaluate("window.shipcad.camera()")
    box = page.rect("#worst button.show-element")
    element = int(page.evaluate("document.querySelector('#worst button.show-element').dataset.element"))
    page.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.wait_for(f"window.shipcad.selected().element === {element}")
    moved = page.evaluate("window.shipcad.camera()")
    assert moved["dist"] < camera["dist"] / 3 and moved["target"] != camera["target"]
    assert page.evaluate("document.getElementById('info').textContent").startswith(f"element {element + 1} ")
    if page.evaluate("document.querySelector('button.show-marker') !== null"):
        box = page.rect("button.show-marker")
        page.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
        page.wait_for("window.shipcad.selected().element === null")
        assert page.evaluate("window.shipcad.camera()")["target"] != moved["target"]
    assert page.problems() == []


@needs_browser
def test_drag_rotates_and_the_wheel_zooms(page):
    page.evaluate("document.getElementById('reset-view').click()")
    box = page.rect("#view")
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    before = page.evaluate("window.shipcad.camera()")
    page.call("Input.dispatchMouseEvent", type="mousePressed", x=x, y=y, button="left", buttons=1, clickCount=1)
    for k in range(1, 6):
        page.call("Input.dispatchMouseEvent", type="mouseMoved", x=x + 20 * k, y=y + 5 * k, button="left", buttons=1)
    page.call("Input.dispatchMouseEvent", type="mouseReleased", x=x + 100, y=y + 25, button="left", buttons=0,
              clickCount=1)
    rotated = page.evaluate("window.shipcad.camera()")
    assert rotated["yaw"] != before["yaw"] and rotated["pitch"] != before["pitch"]
    assert page.evaluate("window.shipcad.selected().element") is None  # a drag is not a pick
    page.call("Input.dispatchMouseEvent", type="mouseWheel", x=x, y=y, deltaX=0, deltaY=-500)
    page.wait_for(f"window.shipcad.camera().dist < {rotated['dist'] * 0.9}")
    assert page.problems() == []


@needs_browser
def test_the_plate_table_sorts_and_filters(page):
    column = "Array.from(document.querySelectorAll('table.plates tbody tr')).filter(r => r.style.display !== 'none')" \
             ".map(r => Number(r.cells[3].textContent.replace(/,/g, '')))"
    heading = page.rect("table.plates th:nth-child(4)")  # elements
    page.click(heading["x"] + 5, heading["y"] + heading["height"] / 2)
    ascending = page.evaluate(column)
    assert ascending == sorted(ascending) and len(set(ascending)) > 1
    page.click(heading["x"] + 5, heading["y"] + heading["height"] / 2)
    assert page.evaluate(column) == sorted(ascending, reverse=True)
    box = page.rect("#plate-filter")
    page.click(box["x"] + 5, box["y"] + box["height"] / 2)
    page.call("Input.insertText", text="elements>100")
    shown = page.evaluate(column)
    assert shown and all(n > 100 for n in shown) and len(shown) == sum(n > 100 for n in ascending)
    assert page.evaluate("document.getElementById('plate-count').textContent").startswith(f"{len(shown)} of ")
    page.evaluate("(() => { const f = document.getElementById('plate-filter'); f.value = '';"
                  "f.dispatchEvent(new Event('input')); })()")
    assert len(page.evaluate(column)) == len(ascending)
    assert page.problems() == []


# ----------------------------------------------------------------------------- without a browser
def shipcad(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "shipcad", *map(str, args)], capture_output=True, text=True,
                          timeout=600, cwd=cwd)


def test_the_page_is_the_same_byte_for_byte_run_after_run(fixture_run, tmp_path):
    again = tmp_path / "again"
    result = shipcad("run", ROOT / "fixtures" / "deck_panel.json", "-o", again, "-q")
    assert result.returncode in (0, 3), result.stderr
    assert (again / "report.html").read_bytes() == (fixture_run / "report.html").read_bytes()


def test_the_page_loads_nothing_from_outside(fixture_run):
    text = (fixture_run / "report.html").read_text()
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*(https?:|//|ftp:)""", text, re.I)
    assert not re.search(r"<link\b|<script\s[^>]*src|@import|url\(\s*['\"]?(https?:|//)", text, re.I)
    assert "Content-Security-Policy" in text and "default-src 'none'" in text
    plates = {int(p) for p in re.findall(r'<tr data-plate="(\d+)"', text)}
    assert plates == dictionary_plates(fixture_run)


def test_mesh_reads_the_repaired_folders_repair_report(fixture_run, tmp_path):
    out = tmp_path / "meshed"
    result = shipcad("mesh", fixture_run, "-o", out, "-q")
    assert result.returncode in (0, 3), result.stderr
    text = (out / "report.html").read_text()
    repair = json.loads((fixture_run / "repair-report.json").read_text())
    assert f"{len(repair['fixes']) + len(repair['warnings'])} fixes and warnings" in text
    assert (out / "report.html").read_bytes() != b""


def test_a_damaged_repair_report_leaves_the_page_without_it(fixture_run, tmp_path):
    folder = tmp_path / "repaired"
    shutil.copytree(fixture_run, folder)
    (folder / "repair-report.json").write_text('{"fixes": [1, {"entities": 7}], "warnings": "x", "short_edges": [')
    out = tmp_path / "meshed"
    result = shipcad("mesh", folder, "-o", out, "-q")
    assert result.returncode in (0, 3), result.stderr
    assert "Traceback" not in result.stderr
    assert "no repair report in this folder" in (out / "report.html").read_text()
    (folder / "repair-report.json").write_text('{"fixes": [1, {"entities": 7, "kind": "odd"}], "warnings": "x"}')
    result = shipcad("mesh", folder, "-o", out, "-q", "--force")
    assert result.returncode in (0, 3) and "Traceback" not in result.stderr, result.stderr
    assert "1 fixes and warnings" in (out / "report.html").read_text()


def test_text_from_the_folder_cannot_break_out_of_the_page():
    from mesher.mesh import Group, ShellMesh
    from mesher.report import report_html

    nodes = np.array([(0, 0, 0), (1, 0, 0), (2, 0, 0), (0, 1, 0), (1, 1, 0), (2, 1, 0)], dtype=float)
    mesh = ShellMesh(nodes=nodes, quads=np.array([(0, 1, 4, 3)]), trias=np.array([(1, 2, 5)]),
                     beams=np.zeros((0, 2), dtype=np.int64), groups=[Group("plate", 3, 10.0)],
                     quad_group=np.array([0]), tria_group=np.array([0]), beam_group=np.zeros(0, dtype=np.int64))
    hostile = "</script><script>alert(1)</script><b>"
    report = {"model": hostile, "backend": hostile, "counts": {}, "scores": {"quality": {}}, "quality_flag": {}}
    repair = {"fixes": [{"kind": hostile, "entities": [hostile]}], "warnings": [hostile]}
    page = report_html(mesh, report, repair=repair)
    assert "<script>alert" not in page and "<b>" not in page
    assert page.count("<script") == 2  # the data and the viewer, nothing else
    assert '<tr data-plate="3"' in page and "2 fixes and warnings" in page


def test_a_hanging_node_is_listed_and_placed(tmp_path):
    from metrics import check_conformity, to_jsonable

    from mesher.mesh import Group, ShellMesh
    from mesher.report import report_html

    # two small quads beside one tall one: the node between the small ones hangs on the tall one's edge
    nodes = np.array([(0, 0, 0), (1, 0, 0), (1, 0.5, 0), (0, 0.5, 0), (1, 1, 0), (0, 1, 0), (2, 0, 0), (2, 1, 0),
                      (3, 0, 0), (3, 1, 0)], dtype=float)
    quads = np.array([(0, 1, 2, 3), (3, 2, 4, 5), (1, 6, 7, 4), (6, 8, 9, 7)])
    mesh = ShellMesh(nodes=nodes, quads=quads, trias=np.zeros((0, 3), dtype=np.int64),
                     beams=np.zeros((0, 2), dtype=np.int64), groups=[Group("plate", 1, 8.0)],
                     quad_group=np.zeros(4, dtype=np.int64), tria_group=np.zeros(0, dtype=np.int64),
                     beam_group=np.zeros(0, dtype=np.int64))
    conformity = check_conformity(nodes, quads, None, None)
    assert conformity["hanging_nodes"] == 1
    report = {"model": "hanging", "counts": {}, "quality_flag": {},
              "scores": {"quality": {}, "conformity": {k: to_jsonable(v) for k, v in conformity.items()
                                                       if not k.endswith(("_array", "_ids", "_pairs"))}}}
    page = report_html(mesh, report)
    assert "hanging node 3 on the edge of nodes 2, 5" in page
    assert 'class="show-problem" data-problem="0"' in page
    data = json.loads(re.search(r'id="shipcad-data">(.*?)</script>', page, re.S).group(1))
    assert data["problems"] == [{"type": "hanging node", "text": "hanging node 3 on the edge of nodes 2, 5",
                                 "xyz": [1.0, 0.5, 0.0]}]
    if CHROMIUM is None or importlib.util.find_spec("websocket") is None:
        return
    (tmp_path / "report.html").write_text(page)
    browser = Browser(tmp_path / "profile")
    try:
        browser.open(tmp_path / "report.html")
        browser.wait_for("window.shipcad && (window.shipcad.ready || window.shipcad.error)")
        assert browser.evaluate("window.shipcad.camera().target") == [0, 0, 0]
        box = browser.rect("button.show-problem")
        browser.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
        # the view centres on the node: (1, 0.5, 0) less the model's centre (1.5, 0.5, 0)
        browser.wait_for("(([x, y, z]) => Math.abs(x + 0.5) < 1e-9 && Math.abs(y) < 1e-9 && Math.abs(z) < 1e-9)"
                         "(window.shipcad.camera().target)")
        assert browser.evaluate("document.getElementById('info').textContent") == data["problems"][0]["text"]
        assert browser.problems() == []
    finally:
        browser.close()


def main(argv: list[str]) -> int:
    """Screenshots of a report for the docs: PREFIX.png (the page's top), PREFIX-plate.png
    (a plate shown from its table row: PLATE, else the first row), PREFIX-worst.png (the
    worst element by angle shown, coloured by eta)."""
    report, prefix = Path(argv[0]), argv[1]
    with tempfile.TemporaryDirectory() as profile:
        browser = Browser(Path(profile))
        try:
            browser.open(report)
            browser.wait_for("window.shipcad && (window.shipcad.ready || window.shipcad.error)", timeout=600)
            next_frames(browser)
            Path(f"{prefix}.png").write_bytes(browser.screenshot({"x": 0, "y": 0, "width": WINDOW[0], "height": 820}))
            plate = argv[2] if len(argv) > 2 else browser.evaluate(
                "document.querySelector('table.plates tbody tr').dataset.plate")
            box = browser.rect(f'table.plates tr[data-plate="{plate}"]')
            browser.click(box["x"] + 20, box["y"] + box["height"] / 2)
            view = browser.rect("#view-section")
            next_frames(browser)
            Path(f"{prefix}-plate.png").write_bytes(browser.screenshot(view))
            browser.evaluate("(() => { const s = document.getElementById('colour-by'); s.value = 'eta';"
                             "s.dispatchEvent(new Event('change')); })()")
            box = browser.rect("#worst button.show-element")
            browser.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
            view = browser.rect("#view-section")
            next_frames(browser)
            Path(f"{prefix}-worst.png").write_bytes(browser.screenshot(view))
            print(browser.problems() or "no console errors, no network requests")
        finally:
            browser.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
