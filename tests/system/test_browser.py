"""End to end in real headless Chromium (Debian's package, driven by Playwright): the real server and
worker (`feetslam serve`), the browser logged in through the login page with the admin key that
`serve` prints on a fresh database, a simulated walk uploaded through the site page's form, a FootSLAM job
started from the page, its progress bar watched to 100%, the map page checked against the API, and a
20,000-hexagon map timed from request to painted page. Screenshots go to test-artifacts/browser/.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from app.engine import transition_map as tm
from app.engine.sim import simulate_office
from app.engine.walk_files import walk_to_csv
from app.web import colours
from app.web.samples import disc_map
from tests import speed

# one xdist group: the module shares one server (its log in ARTIFACTS) and one Chromium
pytestmark = [pytest.mark.browser, pytest.mark.timeout(600), pytest.mark.xdist_group("browser")]

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "test-artifacts" / "browser"
#: the issue's budget for a 20,000-hexagon map page: server generation + browser load and paint, on the
#: quiet machine (scaled by tests/speed.py's slowdown on a slower one)
RENDER_BUDGET_S = 2.0
KEY_LINE = re.compile(r"^admin key: (fs_\S+)$", re.M)
TWO_FRAMES = "() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """`feetslam serve` with one worker on a fresh SQLite database; yields its base URL (the admin key
    it printed is in ``server_log``)."""
    if not os.path.exists(CHROMIUM):
        reason = f"{CHROMIUM} is missing (apt-get install chromium); the browser tests are skipped"
        print(reason)
        pytest.skip(reason)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    folder = tmp_path_factory.mktemp("browser-server")
    port = _free_port()
    env = dict(
        os.environ,
        FEETSLAM_HEARTBEAT_S="0.2",
        FEETSLAM_POLL_INTERVAL_S="0.1",
        FEETSLAM_MAX_UPLOAD_BYTES=str(20 * 1024 * 1024),
    )
    log = open(ARTIFACTS / "server.log", "w")  # noqa: SIM115 (closed below)
    proc = subprocess.Popen(
        [sys.executable, "-m", "app", "serve", "--database-url", f"sqlite:///{folder / 'web.db'}"]
        + ["--port", str(port), "--workers", "1"],
        cwd=ROOT,
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 90
    while True:
        try:
            if httpx.get(f"{base}/healthz", timeout=1.0).status_code == 200:
                break
        except httpx.HTTPError:
            pass
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            log.close()
            pytest.fail(f"the server did not start: {(ARTIFACTS / 'server.log').read_text()[-2000:]}")
        time.sleep(0.2)
    yield base
    proc.send_signal(signal.SIGTERM)  # serve stops its worker too
    try:
        proc.wait(30)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    log.close()


@pytest.fixture(scope="module")
def admin_key(server) -> str:
    """The first admin key, read from the line `feetslam serve` printed for it."""
    found = KEY_LINE.findall((ARTIFACTS / "server.log").read_text())
    assert len(found) == 1, "serve must print the admin key of a fresh database exactly once"
    return found[0]


@pytest.fixture(scope="module")
def api(server, admin_key):
    """The JSON API with the admin key, to check what the pages show."""
    with httpx.Client(base_url=server, headers={"Authorization": f"Bearer {admin_key}"}, timeout=60) as c:
        yield c


@pytest.fixture(scope="module")
def browser(server, tmp_path_factory):
    """One Chromium with a fresh profile for the module."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")),
            executable_path=CHROMIUM,
            args=CHROMIUM_ARGS,
            headless=True,
            viewport={"width": 1400, "height": 1000},
        )
        yield context
        context.close()


@pytest.fixture
def page(browser):
    """A tab that records JavaScript errors and console errors; the test fails if there are any."""
    tab = browser.new_page()
    errors: list[str] = []
    tab.on("console", lambda m: errors.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
    tab.on("pageerror", lambda e: errors.append(f"page error: {e}"))
    tab.errors = errors
    yield tab
    tab.close()
    assert errors == [], errors


def log_in(page, server: str, key: str, path: str) -> None:
    """Ask for ``path``, get sent to the login page, type the key, land on ``path``."""
    page.goto(f"{server}{path}")
    page.wait_for_url(re.compile(r"/login\?next="))
    assert page.locator("header button[data-action=logout]").count() == 0
    page.fill("form[data-action=login] input[name=key]", key)
    page.click("form[data-action=login] button[type=submit]")
    page.wait_for_url(f"{server}{path}")
    assert page.locator("header button[data-action=logout]").is_visible()


def _shot(page, name: str, element: str | None = None) -> None:
    """A screenshot of the whole page, or of the first element matching the selector ``element``."""
    if element is None:
        page.screenshot(path=str(ARTIFACTS / f"{name}.png"), full_page=True)
    else:
        page.locator(element).first.screenshot(path=str(ARTIFACTS / f"{name}.png"))


#: two neighbouring hexagons (q, r), (q + 1, r) of an SVG map: their centres on the screen, px
NEIGHBOUR_CENTRES_JS = """(sel) => {
    const paths = Array.from(document.querySelectorAll(`${sel} path[data-q]`));
    const at = new Map(paths.map(p => [`${p.dataset.q},${p.dataset.r}`, p]));
    for (const p of paths) {
        const next = at.get(`${Number(p.dataset.q) + 1},${p.dataset.r}`);
        if (!next) continue;
        const c = (e) => {
            const b = e.getBoundingClientRect();
            return [b.x + b.width / 2, b.y + b.height / 2];
        };
        return [c(p), c(next)];
    }
    return null;
}"""


def _screen_px_per_m(page, selector: str, hex_radius_m: float = 0.5) -> float:
    """Pixels per metre of a drawn map on the screen: neighbouring hexagons are sqrt(3) R apart."""
    (ax, ay), (bx, by) = page.evaluate(NEIGHBOUR_CENTRES_JS, selector)
    return math.hypot(bx - ax, by - ay) / (math.sqrt(3) * hex_radius_m)


def _is_round_m(length_m: float) -> bool:
    mantissa = length_m / 10 ** math.floor(math.log10(length_m))
    return min(abs(mantissa - m) for m in (1, 2, 5)) < 1e-9


def check_viewer_scale_bar(page) -> float:
    """The map viewer's scale bar is a round number of metres drawn as that many metres of the map on
    the screen (at most 120 px: the longest round length that fits); returns its length."""
    bar = page.locator(".map-canvas .scale-bar")
    length_m = float(bar.get_attribute("data-length-m"))
    width_px = page.evaluate(
        "() => document.querySelector('.map-canvas .scale-bar-line').getBoundingClientRect().width"
    )
    px_per_m = _screen_px_per_m(page, "svg.hexmap .hexes")
    assert _is_round_m(length_m), length_m
    assert width_px == pytest.approx(length_m * px_per_m, abs=1.0)
    assert width_px <= 121 and width_px * 2.5 > 119  # the next round length would be over 120 px
    assert bar.inner_text().strip() == f"{length_m:g} m"
    return length_m


def _rgb(css: str) -> tuple[int, int, int]:
    return tuple(int(v) for v in re.findall(r"\d+", css)[:3])


def test_the_login_page_refuses_a_bad_key_and_logs_in_and_out(server, admin_key, page):
    page.goto(f"{server}/sites/1?units=nats")
    page.wait_for_url(f"{server}/login?next=/sites/1%3Funits%3Dnats")
    assert page.locator("input[type=password][name=key]").count() == 1
    _shot(page, "0-login")
    page.fill(
        "form[data-action=login] input[name=key]", admin_key[:-1] + ("A" if admin_key[-1] != "A" else "B")
    )
    page.click("form[data-action=login] button[type=submit]")
    page.locator("#flash").wait_for(state="visible")
    assert page.inner_text("#flash") == "not a valid key" and "/login?next=" in page.url
    # the browser reports the refused POST /v1/session itself; nothing else may be in the console
    assert [e for e in page.errors if "status of 401" not in e] == [] and len(page.errors) == 1
    page.errors.clear()
    assert page.context.cookies() == []

    # a next pointing at another host is not followed
    page.goto(f"{server}/login?next=//example.com/x")
    page.fill("form[data-action=login] input[name=key]", admin_key)
    page.click("form[data-action=login] button[type=submit]")
    page.wait_for_url(f"{server}/")
    (cookie,) = page.context.cookies()
    assert (cookie["name"], cookie["value"], cookie["httpOnly"]) == ("feetslam_key", admin_key, True)
    assert cookie["sameSite"] == "Strict"
    assert page.evaluate("() => document.cookie") == ""  # HttpOnly: the page script cannot read the key

    page.click("header button[data-action=logout]")
    page.wait_for_url(f"{server}/login")
    assert page.context.cookies() == []
    log_in(page, server, admin_key, "/?units=nats")  # back in, through the login page


def test_upload_a_walk_run_footslam_and_inspect_its_map(server, admin_key, api, page, tmp_path):
    walk = simulate_office(500, 4).walk
    walk_file = tmp_path / "office-walk.csv"
    walk_file.write_text(walk_to_csv(walk))

    # logged in through the login page, a site, then the walk through the site page's upload form
    page.context.clear_cookies()
    log_in(page, server, admin_key, "/")
    page.fill("form[data-action=create-site] input[name=name]", "Office, 2nd floor")
    page.click("form[data-action=create-site] button[type=submit]")
    page.wait_for_url(re.compile(r"/sites/\d+$"))
    site_id = int(page.url.rsplit("/", 1)[1])
    page.set_input_files("form[data-action=upload-walk] input[type=file]", str(walk_file))
    page.fill("form[data-action=upload-walk] input[name=name]", "simulated walk")
    page.click("form[data-action=upload-walk] button[type=submit]")
    page.wait_for_url(re.compile(r"\?uploaded=\d+#walk-\d+$"))
    walk_id = int(re.search(r"uploaded=(\d+)", page.url).group(1))
    (walk_row,) = api.get(f"/v1/walks?site_id={site_id}").json()["items"]
    assert walk_row["id"] == walk_id and walk_row["n_steps"] == 500 and walk_row["name"] == "simulated walk"
    row = page.locator(f"tr:has(#walk-{walk_id})")
    assert "simulated walk" in row.inner_text() and "500" in row.inner_text()
    _shot(page, "1-site-with-walk")

    # start FootSLAM from the page, then watch the progress bar (20 000 particles: a run of seconds, so
    # the bar is seen between 0 and 100 %)
    form = f"form[data-action=run-footslam][data-walk-id='{walk_id}']"
    page.fill(f"{form} input[name=n_particles]", "20000")
    page.fill(f"{form} input[name=snapshot_steps]", "50, 100")
    page.click(f"{form} button[type=submit]")
    page.wait_for_url(re.compile(r"/jobs/\d+$"))
    job_id = int(page.url.rsplit("/", 1)[1])
    bar = page.locator(".job-head .progress")
    seen, shot_running = [], False
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        seen.append(int(bar.get_attribute("aria-valuenow")))
        if 0 < seen[-1] < 100 and not shot_running:
            _shot(page, "2-job-running")
            shot_running = True
        if seen[-1] == 100 and page.locator("#job-results[data-loaded=succeeded]").count():
            break
        time.sleep(0.05)
    assert seen[-1] == 100, seen[-20:]
    assert seen == sorted(seen), "the progress bar went backwards"
    assert any(0 < v < 100 for v in seen), f"no progress between 0 and 100 % was shown: {sorted(set(seen))}"
    assert page.inner_text(".job-head .pct") == "100%"
    assert page.inner_text(".job-head [data-role=status]") == "succeeded"
    job = api.get(f"/v1/jobs/{job_id}").json()
    assert job["status"] == "succeeded" and job["progress"] == 1.0
    assert job["params"]["n_particles"] == 20000 and job["params"]["snapshot_steps"] == [50, 100]
    page.wait_for_function("() => document.querySelectorAll('img[data-loaded]').length > 0")
    _shot(page, "3-job-done")
    acc_id = job["result"]["maps"]["accumulated"]

    # the map page: every hexagon drawn, the entropy box shows the API's values
    page.click(f"#job-results .caption a[href='/maps/{acc_id}?units=bits']")
    page.wait_for_url(re.compile(rf"/maps/{acc_id}\?units=bits$"))
    fig = api.get(f"/v1/maps/{acc_id}/entropy").json()
    assert page.locator("svg.hexmap .hexes path[data-q]").count() == fig["hexes"] == job_hexes(api, acc_id)
    for ident, key in (
        (f"#map-entropy-{acc_id}", "map_entropy"),
        (f"#step-entropy-rate-{acc_id}", "step_entropy_rate"),
    ):
        box = page.locator(ident)
        assert float(box.get_attribute("data-value")) == fig[key]
        assert box.inner_text() == f"{fig[key]:.4f} bits"
    assert (
        page.locator("svg.hexmap .walk-path").count() == 1
        and page.locator("svg.hexmap path.start").count() == 1
    )
    _shot(page, "4-map")
    first_bar_m = check_viewer_scale_bar(page)
    _shot(page, "4a-map-scale-bar", ".map-canvas")

    # hovering the start hexagon shows its six counts
    counts = {(h["q"], h["r"]): h["counts"] for h in api.get(f"/v1/maps/{acc_id}/file").json()["hexes"]}
    page.locator("svg.hexmap path[data-q='0'][data-r='0']").hover(force=True)
    tip = page.locator(".map-viewer .hex-tip")
    tip.wait_for(state="visible")
    text = tip.inner_text()
    assert text.startswith("hexagon (q, r) = (0, 0)")
    shown = [float(v) for v in re.findall(r"k=\d \(\d+ deg\): ([-\d.e+]+)", text)]
    np.testing.assert_allclose(shown, counts[(0, 0)], rtol=1e-5)

    # zoom with the wheel and pan by dragging: the viewBox follows once the gesture pauses
    vb0 = [float(v) for v in page.get_attribute("svg.hexmap", "viewBox").split()]
    box = page.locator(".map-canvas").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(cx, cy)
    page.mouse.wheel(0, -600)
    page.wait_for_function(
        "(vb) => document.querySelector('svg.hexmap').getAttribute('viewBox') !== vb",
        arg=" ".join(f"{v:.3f}" for v in vb0),
    )
    vb1 = [float(v) for v in page.get_attribute("svg.hexmap", "viewBox").split()]
    assert vb1[2] == pytest.approx(vb0[2] * math.exp(-600 * 0.0015), rel=1e-3)  # zoomed in
    zoomed_bar_m = check_viewer_scale_bar(page)  # still that many metres at the new scale
    assert zoomed_bar_m < first_bar_m  # 2.46x closer: a shorter round length fits
    _shot(page, "4b-map-zoomed-scale-bar", ".map-canvas")
    page.mouse.move(cx, cy)
    page.mouse.down()
    page.mouse.move(cx + 120, cy + 40, steps=6)
    page.mouse.up()
    page.wait_for_function(
        "(x) => Number(document.querySelector('svg.hexmap').getAttribute('viewBox').split(' ')[0]) < x",
        arg=vb1[0] - 1e-3,
    )
    vb2 = [float(v) for v in page.get_attribute("svg.hexmap", "viewBox").split()]
    assert (
        vb2[2:] == vb1[2:] and vb2[0] < vb1[0] and vb2[1] < vb1[1]
    )  # moved right and down: view went left/up
    _shot(page, "5-map-zoomed")

    # shade by per-hexagon map entropy: fills come from that mode's palette
    page.select_option("select[data-role=shade]", "map_entropy")
    assert "shade-map_entropy" in page.get_attribute("svg.hexmap", "class")
    fills = page.evaluate(
        "() => Array.from(document.querySelectorAll('svg.hexmap .hexes path[data-q]')).slice(0, 40)"
        ".map(p => [p.getAttribute('class'), getComputedStyle(p).fill])"
    )
    for cls, fill in fills:
        b = int(next(c for c in cls.split() if c.startswith("h"))[1:])
        assert _rgb(fill) == tuple(int(v) for v in colours.PALETTES["map_entropy"][b])
    assert page.locator(".legend[data-shade=map_entropy]").is_visible()
    assert not page.locator(".legend[data-shade=visits]").is_visible()
    assert "shade=map_entropy" in page.url
    _shot(page, "6-map-entropy-shading")

    # nats: the box follows the API in nats
    page.click(".entropy-box .units-switch a:text('nats')")
    page.wait_for_url(re.compile(r"units=nats"))
    nats = api.get(f"/v1/maps/{acc_id}/entropy?units=nats").json()
    assert float(page.get_attribute(f"#map-entropy-{acc_id}", "data-value")) == nats["map_entropy"]
    assert page.inner_text(f"#map-entropy-{acc_id}") == f"{nats['map_entropy']:.4f} nats"

    # the PNG (without the path), decoded by Chromium's own decoder: the right size, the start hexagon red
    svg_doc = api.get(f"/v1/maps/{acc_id}/render.svg?paths=false&px_per_m=30").text  # the PNG's layout
    box_m = re.search(r'viewBox="([-\d.]+) ([-\d.]+) ([\d.]+) ([\d.]+)"', svg_doc).groups()
    x0, y0, w_m, h_m = (float(v) for v in box_m)
    x, y = 0.0, 0.0  # the start hexagon's centre
    decoded = page.evaluate(
        """async ([id, row, col]) => {
            const r = await fetch(`/v1/maps/${id}/render.png?px_per_m=30&paths=false`);
            const bitmap = await createImageBitmap(await r.blob());
            const canvas = new OffscreenCanvas(bitmap.width, bitmap.height);
            const ctx = canvas.getContext('2d');
            ctx.drawImage(bitmap, 0, 0);
            const rgba = Array.from(ctx.getImageData(col, row, 1, 1).data);
            return {w: bitmap.width, h: bitmap.height, rgba};
        }""",
        [acc_id, int((-y - y0) * 30), int((x - x0) * 30)],
    )
    assert (decoded["w"], decoded["h"]) == (round(w_m * 30), round(h_m * 30))  # with the bar's strip
    assert tuple(decoded["rgba"][:3]) == colours._rgb(colours.START_RED)

    # the SVG and the PNG opened on their own, with metre axes: the SVG's bar is its length on the screen
    page.goto(f"{server}/v1/maps/{acc_id}/render.svg?axes=true&paths=false&px_per_m=30")
    bar_m = float(page.get_attribute("g.scale-bar", "data-length-m"))
    bar_px = page.evaluate("() => document.querySelector('g.scale-bar rect').getBoundingClientRect().width")
    assert _is_round_m(bar_m) and bar_px == pytest.approx(bar_m * 30, abs=0.5)
    assert bar_px == pytest.approx(bar_m * _screen_px_per_m(page, "g.hexes"), abs=1.0)
    assert page.locator("line.tick-x").count() > 2 and page.locator("line.tick-y").count() > 2
    _shot(page, "4c-render-svg-axes")
    page.goto(f"{server}/v1/maps/{acc_id}/render.png?axes=true&paths=false&px_per_m=30")
    _shot(page, "4d-render-png-axes")
    page.wait_for_timeout(300)  # the browser's own /favicon.ico request is answered too: no 404 logged
    assert page.errors == []

    # align the best particle's map onto the accumulated map from the site page's form (Figs. 12-14)
    best_id = job["result"]["maps"]["best"]
    page.goto(f"{server}/sites/{site_id}")
    page.select_option("form[data-action=run-align] select[name=map_id]", str(best_id))
    page.select_option("form[data-action=run-align] select[name=reference_map_id]", str(acc_id))
    page.fill("form[data-action=run-align] input[name=rotation_step_deg]", "10")
    page.fill("form[data-action=run-align] input[name=max_shift_m]", "4")
    page.click("form[data-action=run-align] button[type=submit]")
    page.wait_for_url(re.compile(r"/jobs/\d+$"))
    align_id = int(page.url.rsplit("/", 1)[1])
    page.wait_for_selector(
        "#job-results[data-loaded=succeeded], .job-head[data-status=succeeded]", timeout=120_000
    )
    page.wait_for_selector("svg.plot#align-rotation")
    align = api.get(f"/v1/jobs/{align_id}").json()
    assert align["kind"] == "align" and align["inputs"] == {"map_id": best_id, "reference_map_id": acc_id}
    assert align["params"]["rotation_step_deg"] == 10.0 and align["params"]["max_shift_m"] == 4.0
    assert page.locator("svg.plot").count() == 3
    assert page.locator(f"#job-results .entropy[data-value='{align['result']['score']!r}']").count() == 1
    page.wait_for_function("() => document.querySelectorAll('img[data-loaded]').length === 3")
    _shot(page, "8-alignment-job")
    # the result: the aligned map the job stored over Q, in two colours with a legend
    aligned_id = align["result"]["maps"]["aligned"]
    for role, map_id in (("aligned", aligned_id), ("reference", acc_id)):
        drawn = page.locator(f"#align-overlay g[data-role={role}] path")
        assert drawn.count() == job_hexes(api, map_id)
    fills = page.evaluate(
        "() => Array.from(document.querySelectorAll('#align-overlay g.overlay-map'),"
        " g => getComputedStyle(g).fill)"
    )
    assert len(set(fills)) == 2
    assert page.locator("#align-overlay .overlay-keys li").count() == 3
    assert page.locator("#align-overlay").is_visible()
    overlay_bar_m = float(page.get_attribute("#align-overlay g.scale-bar", "data-length-m"))
    overlay_bar_px = page.evaluate(
        "() => document.querySelector('#align-overlay g.scale-bar rect').getBoundingClientRect().width"
    )
    assert overlay_bar_px == pytest.approx(overlay_bar_m * _screen_px_per_m(page, "#align-overlay"), abs=1.0)
    _shot(page, "9-alignment-overlay", "#align-overlay")


def job_hexes(api, map_id: int) -> int:
    return api.get(f"/v1/maps/{map_id}").json()["hexes"]


@pytest.mark.exclusive  # a 2 s render budget: alone on the machine under pytest-xdist
def test_a_20000_hexagon_map_page_renders_within_two_seconds(server, admin_key, api, page):
    tmap = disc_map(20_000, np.random.default_rng(20000))
    body = tm.dumps(tmap)
    ids = []
    for _ in range(2):  # two copies: two cold loads (nothing of either map is cached by the server)
        r = api.post("/v1/maps", content=body, headers={"content-type": "application/json"})
        assert r.status_code == 201, r.text
        ids.append(r.json()["id"])
    if not page.context.cookies():
        log_in(page, server, admin_key, "/")
    figures = []
    for map_id in ids:
        t0 = time.perf_counter()
        page.goto(f"{server}/maps/{map_id}", wait_until="load")
        page.evaluate(TWO_FRAMES)  # the first frames after load are painted
        elapsed = time.perf_counter() - t0
        nav = json.loads(page.evaluate("() => JSON.stringify(performance.getEntriesByType('navigation')[0])"))
        assert page.locator("svg.hexmap .hexes path[data-q]").count() == 20_000
        figures.append(
            {
                "total_s": elapsed,
                "server_s": (nav["responseStart"] - nav["requestStart"]) / 1000,
                "download_s": (nav["responseEnd"] - nav["responseStart"]) / 1000,
                "browser_s": (nav["loadEventEnd"] - nav["responseEnd"]) / 1000,
                "html_bytes": nav["decodedBodySize"],
                "wire_bytes": nav["encodedBodySize"],
            }
        )
    for f in figures:
        print(
            f"20,000-hexagon map page: total {f['total_s']:.3f} s = server {f['server_s']:.3f} s"
            f" + download {f['download_s']:.3f} s + browser load {f['browser_s']:.3f} s (+ paint);"
            f" HTML {f['html_bytes']:,} bytes, {f['wire_bytes']:,} on the wire"
        )
    best = min(f["total_s"] for f in figures)
    budget_s = RENDER_BUDGET_S * speed.slowdown()  # the budget is the quiet machine's (tests/speed.py)
    print(f"budget {budget_s:.2f} s ({RENDER_BUDGET_S} s on the quiet machine)")
    assert best < budget_s, figures

    # still usable: a wheel step answers within a frame or two, hover shows a hexagon
    box = page.locator(".map-canvas").bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    t0 = time.perf_counter()
    page.mouse.wheel(0, -200)
    page.evaluate(TWO_FRAMES)
    wheel_s = time.perf_counter() - t0
    print(f"20,000-hexagon map: wheel step to painted frame {wheel_s:.3f} s")
    assert wheel_s < 0.5
    page.wait_for_timeout(300)
    page.mouse.move(box["x"] + box["width"] / 2 + 3, box["y"] + box["height"] / 2 + 3)
    page.locator(".map-viewer .hex-tip").wait_for(state="visible")
    assert page.inner_text(".map-viewer .hex-tip").startswith("hexagon (q, r) = (")
    _shot(page, "7-map-20000-hexagons")


def test_a_200_character_name_keeps_every_page_at_the_viewport_width(server, admin_key, api, page):
    """Names of 200 characters without a space (site, walk, map) are cut with an ellipsis or wrapped:
    no page gets wider than the browser's viewport, and a cut name shows whole on hover (title)."""
    long = {k: k[0].upper() + "x" * 199 for k in ("site", "walk", "map")}
    assert {len(v) for v in long.values()} == {200}  # the longest name the API takes
    site = api.post("/v1/sites", json={"name": long["site"], "description": "d" * 400}).json()
    steps = simulate_office(60, 9).walk
    walk = api.post(
        "/v1/walks",
        data={"site_id": site["id"], "name": long["walk"]},
        files={"file": ("w.csv", walk_to_csv(steps))},
    )
    assert walk.status_code == 201, walk.text
    body = tm.dumps(disc_map(300, np.random.default_rng(3)))
    made = [
        api.post(f"/v1/maps?site_id={site['id']}&name={long['map']}", content=body,
                 headers={"content-type": "application/json"}).json()["id"]
        for _ in range(2)
    ]  # fmt: skip
    job = api.post("/v1/jobs", json={"kind": "transform_map", "map_id": made[0]})
    assert job.status_code == 202, job.text
    if not page.context.cookies():
        log_in(page, server, admin_key, "/")
    viewport = page.viewport_size["width"]
    for path in ("/", f"/sites/{site['id']}", f"/maps/{made[0]}", f"/jobs/{job.json()['id']}"):
        page.goto(f"{server}{path}")
        widths = page.evaluate(
            "() => [document.documentElement.scrollWidth, document.documentElement.clientWidth,"
            " document.body.scrollWidth]"
        )
        assert max(widths[0], widths[2]) <= widths[1] <= viewport, (path, widths)
        for what in ("site", "walk", "map"):
            cut = page.locator(f".name[title='{long[what]}']")
            for i in range(cut.count()):  # each one cut, the whole name in its title
                el = cut.nth(i)
                assert el.evaluate("e => e.scrollWidth > e.clientWidth"), (path, what)
                assert el.text_content() == long[what]
        if path == f"/sites/{site['id']}":
            assert page.locator(f"table.walks .name[title='{long['walk']}']").count() == 1
            assert page.locator(f"table.maps .name[title='{long['map']}']").count() == 2
            _shot(page, "10-long-names-site")
        if path == "/":
            assert page.locator(f"table.sites .name[title='{long['site']}']").count() == 1
        if path.startswith("/maps/"):  # the title holds the whole name, wrapped
            assert long["map"] in page.inner_text("h1") and page.locator("h1").bounding_box()["height"] > 40


def test_the_api_docs_render_offline_from_packaged_assets(server, page):
    """/docs (Swagger UI) and /redoc load every script and style from this server: no CDN request."""
    requested: list[str] = []
    page.on("request", lambda r: requested.append(r.url))
    page.goto(f"{server}/docs")
    page.locator(".swagger-ui .info .title").wait_for(state="visible", timeout=20_000)
    assert page.inner_text(".swagger-ui .info .title").startswith("feetslam")
    assert page.locator(".opblock").count() > 20  # every operation of the document is listed
    _shot(page, "docs-swagger")
    page.goto(f"{server}/redoc")
    page.locator("h1", has_text="feetslam").first.wait_for(state="visible", timeout=20_000)
    local = (server, "data:", f"blob:{server}")  # ReDoc runs its search in a worker made from a blob
    foreign = [u for u in requested if not u.startswith(local)]
    assert foreign == [], foreign


def test_a_cancelled_turbo_job_shows_its_finished_rounds_and_links_its_children(server, admin_key, api, page):
    """A Turbo FeetSLAM job cancelled once round 0 is merged: its page says after which round it was
    cancelled, draws the kept rounds' results and links every child job (issue 17)."""
    site = api.post("/v1/sites", json={"name": "cancelled turbo"}).json()["id"]
    walk_ids = []
    for i, w in enumerate(simulate_office(120, seed=4, n_walkers=3).walkers):
        r = api.post("/v1/walks", data={"site_id": site}, files={"file": (f"w{i}.csv", walk_to_csv(w.walk))})
        walk_ids.append(r.json()["id"])
    params = {"rounds": 6, "rotation_step_deg": 15.0, "max_shift_m": 20.0, "footslam": {"n_particles": 200}}
    job = api.post("/v1/jobs", json={"kind": "turbo_feetslam", "walk_ids": walk_ids, "params": params})
    assert job.status_code == 202, job.text
    job_id = job.json()["id"]
    deadline = time.monotonic() + 120
    while not (api.get(f"/v1/jobs/{job_id}").json().get("result") or {}).get("rounds"):
        assert time.monotonic() < deadline, api.get(f"/v1/jobs/{job_id}").json()
        time.sleep(0.2)
    assert api.post(f"/v1/jobs/{job_id}/cancel").status_code == 200
    done = api.get(f"/v1/jobs/{job_id}").json()
    assert done["status"] == "cancelled"
    kept = [r["round"] for r in done["result"]["rounds"]]
    assert kept[0] == 0 and kept == list(range(len(kept))) and len(kept) < 7
    children = api.get("/v1/jobs", params={"parent_id": job_id, "limit": 500}).json()["items"]
    assert len(children) >= 3 and {c["status"] for c in children[:3]} == {"succeeded"}

    page.goto(f"{server}/jobs/{job_id}")
    if "/login" in page.url:  # run alone: this browser has not logged in yet
        log_in(page, server, admin_key, f"/jobs/{job_id}")
    page.wait_for_selector(
        "#job-results[data-loaded=cancelled], .job-head[data-status=cancelled]", timeout=30_000
    )
    assert f"cancelled after round {kept[-1]}" in page.inner_text("#job-results")
    for c in children:
        assert page.locator(f"#job-results a[href='/jobs/{c['id']}']").count() == 1
    merged = done["result"]["maps"]["merged"]
    assert page.locator(f"#job-results a[href^='/maps/{merged}']").count() >= 1
    _shot(page, "11-turbo-cancelled")


def test_the_site_map_page_plots_its_versions_and_rebuilds_from_its_button(server, admin_key, api, page):
    """Three office maps and a corridor of another building uploaded to a site (automatic joining by
    the server's worker): the site map page shows version 3, plots the three versions' figures as the
    API gives them, lists the corridor as not merged, and its rebuild button queues a rebuild whose
    job page it opens; the finished rebuild is version 4 (issue 21)."""
    from tests.engine.test_alignment import _corridor, _corridor_walk
    from tests.engine.test_merge import office_maps

    site = api.post("/v1/sites", json={"name": "site map page"}).json()["id"]
    corridor = tm.TransitionMap.from_path(_corridor_walk(_corridor(3), np.random.default_rng(5)))
    for tmap in [*office_maps()[:3], corridor]:
        r = api.post("/v1/maps", params={"site_id": site}, content=tm.dumps(tmap),
                     headers={"content-type": "application/json"})  # fmt: skip
        assert r.status_code == 201, r.text
    deadline = time.monotonic() + 120
    while True:
        items = api.get(f"/v1/sites/{site}/map/contributions").json()["items"]
        if all(c["status"] in ("merged", "not_merged") for c in items):
            break
        assert time.monotonic() < deadline, items
        time.sleep(0.2)
    versions = api.get(f"/v1/sites/{site}/map/versions").json()["items"]
    assert [v["version"] for v in versions] == [1, 2, 3]

    page.goto(f"{server}/sites/{site}/map")
    if "/login" in page.url:
        log_in(page, server, admin_key, f"/sites/{site}/map")
    assert page.get_attribute("#site-map-summary", "data-version") == "3"
    plot = page.locator("svg#plot-version-map-entropy")
    assert plot.is_visible()
    points = plot.locator("polyline.series").first.get_attribute("points").split()
    assert len(points) == 3  # one per version
    rows = page.locator("table.site-map-contributions tbody tr")
    assert rows.count() == 4
    assert "not_merged" in page.inner_text("table.site-map-contributions")
    # the suggested areas outlined on the map, as many as the API lists
    areas = api.get(f"/v1/sites/{site}/map/suggestions").json()["areas"]
    assert page.locator("svg.hexmap g.mark").count() == len(areas) > 0
    assert page.locator("table.site-map-suggestions tbody tr").count() == len(areas)
    assert page.locator("svg.hexmap g.mark path").first.is_visible()
    _shot(page, "12-site-map")
    _shot(page, "12-site-map-suggestions", "div.map-viewer")
    _shot(page, "12-site-map-history", "div.plots")
    page.click("button[data-action=rebuild-site-map]")
    page.wait_for_url(re.compile(r".*/jobs/\d+$"), timeout=30_000)
    job_id = int(page.url.rsplit("/", 1)[1])
    assert api.get(f"/v1/jobs/{job_id}").json()["kind"] == "site_map_rebuild"
    deadline = time.monotonic() + 120
    while api.get(f"/v1/jobs/{job_id}").json()["status"] != "succeeded":
        assert time.monotonic() < deadline, api.get(f"/v1/jobs/{job_id}").json()
        time.sleep(0.2)
    page.goto(f"{server}/sites/{site}/map")
    assert page.get_attribute("#site-map-summary", "data-version") == "4"
    assert (
        len(
            page.locator("svg#plot-version-map-entropy polyline.series").first.get_attribute("points").split()
        )
        == 4
    )
