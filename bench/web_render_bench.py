"""Time the browser view's drawing of a 20,000-hexagon map: per-hexagon layer, SVG, page, PNG.

    .venv/bin/python bench/web_render_bench.py [--hexes 20000] [--repeat 5]

Prints min/median wall time of each stage (server side; the browser's load time is measured by
tests/system/test_browser.py) and the SVG / page sizes. Uses a fresh SQLite database in a temporary folder.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time

import numpy as np

from app.engine import transition_map as tm
from app.web.samples import disc_map


def _time(fn, repeat: int) -> tuple[float, float, object]:
    out, times = None, []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), statistics.median(times), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hexes", type=int, default=20_000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    from fastapi.testclient import TestClient

    from app.config import Settings
    from app.db.migrate import upgrade
    from app.db.session import make_engine, make_session_factory
    from app.main import create_app
    from app.services import keys, scope
    from app.web import data, png, views

    url = f"sqlite:///{tempfile.mkdtemp(prefix='web-bench-')}/bench.db"
    upgrade(url)
    factory = make_session_factory(make_engine(url))
    app = create_app(Settings(database_url=url), factory)
    with scope.internal(), factory() as session:
        key = keys.create_key(session, None, "admin", "web render bench")[1]
    tmap = disc_map(args.hexes, np.random.default_rng(7))
    with TestClient(app, headers={"Authorization": f"Bearer {key}"}) as client:
        r = client.post("/v1/maps", content=tm.dumps(tmap), headers={"content-type": "application/json"})
        map_id = r.json()["id"]
        with scope.internal(), factory() as session:
            row = data.map_service.get_map(session, map_id)
            stages = {
                "layer (parse + per-hexagon entropies)": lambda: data.map_layer(session, map_id, "bits"),
            }
            layer = data.map_layer(session, map_id, "bits")
            overlay = data.map_overlay(session, row)
            stages["SVG"] = lambda: views.map_svg(layer, overlay, "visits")
            stages["PNG (rasterise + encode)"] = lambda: png.encode_png(png.rasterise(layer))
            print(f"map of {tmap.n_hexes:,} hexagons; {args.repeat} runs each (min / median wall s)")
            for name, fn in stages.items():
                lo, med, out = _time(fn, args.repeat)
                size = f", {len(out):,} characters" if isinstance(out, str) else ""
                size = f", {len(out):,} bytes" if isinstance(out, bytes) else size
                print(f"  {name:<40} {lo:.3f} / {med:.3f}{size}")

        def page_uncached():
            app.state.web_cache = None
            app.state.map_cache = data.MapCache(0)
            return client.get(f"/maps/{map_id}", headers={"accept-encoding": "gzip"})

        lo, med, resp = _time(page_uncached, args.repeat)
        print(f"  {'GET /maps/{id} (nothing cached)':<40} {lo:.3f} / {med:.3f}, "
              f"{len(resp.content):,} bytes HTML, gzip on the wire")  # fmt: skip
        app.state.map_cache = data.MapCache(64)
        client.get(f"/maps/{map_id}")
        lo, med, _ = _time(
            lambda: client.get(f"/maps/{map_id}", headers={"accept-encoding": "gzip"}), args.repeat
        )
        print(f"  {'GET /maps/{id} (SVG cached)':<40} {lo:.3f} / {med:.3f}")


if __name__ == "__main__":
    main()
