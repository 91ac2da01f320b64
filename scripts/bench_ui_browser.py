"""The sketching page as a user feels it, measured in a real browser.

Serves the app (default database unless ``--db``) on 127.0.0.1, opens Debian's chromium
through playwright-python (``executable_path``, headless) and uses real mouse events:

* **hints**: draws ``--sketches`` different seven-stroke sketches (hand-drawn-looking
  strokes of random database entries, pointer moves at a mouse's ``--hz``), waiting for
  each stroke's hints before the next.
  The page's own clock times each stroke: ``pointerup`` on the ink canvas to the moment
  the canvas script has redrawn the hint layer (its ``data-hints`` counter changes, set
  after drawing). Once with one user, once with ``--users`` users drawing at the same
  time (one browser context each), and once with one user fitting over and over while
  the others draw (a fit must not hold up anybody's hints).
* **fit**: the time from the click on "Fit pose" to the first streamed pose on the
  canvas, the longest gap between two updates, and the end of the fit against its
  budget, for budgets ``--budgets``.
* **drag**: drags the left wrist of the fitted pose along a path; each pointer move to the
  pose redrawn (the page's clock).

Prints median / p95 / max per run, the strokes whose hints never came (within 10 s), and
the machine's load.

    python scripts/bench_ui_browser.py [--db FILE] [--sketches 3] [--users 4] [--budgets 1 3] [--hints-only]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import os
import re
import shutil
import socket
import statistics

import numpy as np
from playwright.async_api import TimeoutError as PlaywrightTimeout

from sketchfit.database.store import default_database, load_database
from sketchfit.fitting.noise import NoiseConfig, draw_strokes
from sketchfit.render.frames import CanvasFrame

ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]

WATCH = """() => {
  const root = document.querySelector('.sf-root');
  const ink = document.querySelector('canvas.sf-ink');
  window.__sf = { up: 0, hints: [], events: {} };
  ink.addEventListener('pointerup', () => { window.__sf.up = performance.now(); }, true);
  for (const t of ['pointerdown', 'pointermove', 'pointerup', 'pointercancel', 'lostpointercapture'])
    ink.addEventListener(t, () => { window.__sf.events[t] = (window.__sf.events[t] || 0) + 1; }, true);
  new MutationObserver(() => window.__sf.hints.push(performance.now()))
    .observe(root, { attributes: true, attributeFilter: ['data-hints'] });
}"""


def sketches(db, n: int, seed: int) -> list[list[np.ndarray]]:
    """``n`` seven-stroke sketches of random entries, canvas pixels, at most 40 points a stroke."""
    rng = np.random.default_rng(seed)
    out = []
    for e in rng.choice(db.num_entries, size=n, replace=False):
        px = CanvasFrame(720, 720, (360.0, 380.0), 1.0, image=db.frame).place(db.entry_pixels(int(e))[0]).numpy()
        strokes = draw_strokes(px, rng, NoiseConfig())
        out.append([s[np.linspace(0, len(s) - 1, min(len(s), 40)).round().astype(int)] for s in strokes])
    return out


async def open_page(browser, url: str):
    ctx = await browser.new_context(viewport={"width": 1500, "height": 1150})
    page = await ctx.new_page()
    await page.goto(url, wait_until="load")
    await page.wait_for_function("document.querySelector('.sf-root') && +document.querySelector('.sf-root').dataset.hints >= 1",
                                 timeout=60000)
    await asyncio.sleep(0.5)
    await page.evaluate(WATCH)
    await page.evaluate(f"document.querySelector('canvas.sf-ink').__mark = 1; window.__page = {S}.page")
    return ctx, page


async def user(browser, url: str, drawings: list[list[np.ndarray]], keep: bool = False, label: str = ""):
    ctx, page = await open_page(browser, url)
    out = await draw_all(page, drawings)
    CALLS.setdefault(label, []).extend(await page.evaluate(f"{S}.timings"))
    if keep:
        return out, ctx, page
    await ctx.close()
    return out


async def draw_all(page, drawings, clear: bool = True) -> list[float]:
    out = []
    for si, strokes in enumerate(drawings):
        for k, pts in enumerate(strokes):
            box = await page.locator("canvas.sf-ink").bounding_box()  # where it is now (the page may reflow)
            seen = await page.evaluate("window.__sf.hints.length")
            await page.mouse.move(box["x"] + pts[0][0], box["y"] + pts[0][1])
            await page.mouse.down()
            for q in pts[1:]:
                await page.mouse.move(box["x"] + q[0], box["y"] + q[1])
                await asyncio.sleep(PACE_S)
            await page.mouse.up()
            try:
                await page.wait_for_function(f"window.__sf.hints.length > {seen}", timeout=10000)
            except PlaywrightTimeout:  # no hints for this stroke: counted, not timed
                out.append(math.nan)
                LOST.append([si, k] + await page.evaluate(
                    f"[{S}.lastError || '', {S}.strokes.length, {S}.sent, {S}.applied, "
                    f"!!document.querySelector('canvas.sf-ink').__mark, window.__page === {S}.page, "
                    f"JSON.stringify(window.__sf.events), {S}.current ? {S}.current.points.length : -1]"))
                continue
            up, redrawn = await page.evaluate("[window.__sf.up, window.__sf.hints[window.__sf.hints.length - 1]]")
            out.append(redrawn - up)
        if not clear:
            break
        seen = await page.evaluate("window.__sf.hints.length")
        await page.locator(".sf-clear").click()
        with contextlib.suppress(PlaywrightTimeout):
            await page.wait_for_function(f"window.__sf.hints.length > {seen}", timeout=10000)
    return out


S = "window.sketchfit.canvas"
CALLS: dict[str, list] = {}  # per run: the page's timings of its stroke calls (round trip, server, redraw)
LOST: list = []  # (the page's last error, strokes, calls sent, applied) of each stroke whose hints never came
PACE_S = 1 / 60  # between two pointer moves: a mouse's 60 events a second (set by --hz)


async def set_budget(page, budget: float) -> None:
    box = page.locator("#sf-budget input[type=number]")
    await box.fill(str(budget))
    await box.press("Enter")
    await asyncio.sleep(0.3)


async def fit_once(page, budget: float) -> dict:
    """Click "Fit pose" and time the streamed updates in the page's clock."""
    await set_budget(page, budget)
    n0 = await page.evaluate(f"{S}.fitTimes.length")
    await page.evaluate("window.__sf.click = performance.now()")
    await page.click("#sf-fit")
    await page.wait_for_function("/fitting/.test(document.querySelector('#sf-status').innerText)", timeout=60000)
    await page.wait_for_function("/ms of/.test(document.querySelector('#sf-status').innerText)", timeout=60000)
    click, times = await page.evaluate(f"[window.__sf.click, {S}.fitTimes.slice({n0})]")
    status = await page.inner_text("#sf-status")
    m = re.search(r"([0-9]+) ms of", status)
    gaps = np.diff([click, *times])
    return {"budget": budget, "updates": len(times), "first_ms": times[0] - click if times else math.nan,
            "max_gap_ms": float(gaps[1:-1].max()) if len(gaps) > 2 else math.nan,
            "end_ms": times[-1] - click if times else math.nan, "refine_ms": float(m.group(1)) if m else math.nan}


async def fitter(page, stop: asyncio.Event, budget: float) -> int:
    """Fit over and over until ``stop`` (the busy user of the fitting run)."""
    n = 0
    while not stop.is_set():
        await fit_once(page, budget)
        n += 1
    return n


async def drag_wrist(page, steps: int = 20) -> list[float]:
    """Drag the left wrist along a small circle with real mouse events; the page's times per move."""
    box = await page.locator("canvas.sf-ink").bounding_box()
    j = await page.evaluate(f"{S}.fit.joints[6]")
    n0 = await page.evaluate(f"{S}.dragTimes.length")
    await page.mouse.move(box["x"] + j[0], box["y"] + j[1])
    await page.mouse.down()
    for k in range(1, steps + 1):
        a = 2 * math.pi * k / steps
        await page.mouse.move(box["x"] + j[0] + 30 * math.sin(a), box["y"] + j[1] - 25 * (1 - math.cos(a)))
        await asyncio.sleep(PACE_S)
    await page.mouse.up()
    await page.wait_for_function(f"!{S}.drag", timeout=10000)
    return await page.evaluate(f"{S}.dragTimes.slice({n0})")


def row(label: str, ms: list[float]) -> str:
    a = np.array(ms)
    lost, a = int(np.isnan(a).sum()), a[~np.isnan(a)]
    return (f"| {label} | {len(a) + lost} | {lost} | {statistics.median(a):.0f} | {np.percentile(a, 95):.0f} | "
            f"{a.max():.0f} |")


def print_hints(args, drawings, load, single, many, others, fits_done: int) -> None:
    print(f"mouse-up -> hints redrawn, measured in the page; {len(drawings)} seven-stroke sketches per user, "
          f"pointer moves at {args.hz:g} Hz; "
          f"load average at the phases' ends {', '.join(f'{v:.2f}' for v in load)}\n")
    print("| users | strokes | no hints within 10 s | median ms | p95 ms | max ms |\n|---|---:|---:|---:|---:|---:|")
    print(row("1", single))
    print(row(f"{args.users} at once (all strokes)", [v for m in many for v in m]))
    if others:
        print(row(f"{args.users - 1} drawing while 1 fits ({fits_done} fits of 3 s)", [v for m in others for v in m]))
    print("\nWhere a stroke's time goes (the page's clock: the direct call's round trip, the server's own time in it, "
          "the redraw), median / p95 ms\n")
    print("| run | calls | round trip | server | redraw |\n|---|---:|---:|---:|---:|")
    for label, name in (("1", "1 user"), ("many", f"{args.users} at once"), ("fit", "while 1 fits")):
        t = CALLS.get(label, [])
        if t:
            cols = [np.array([x[k] for x in t if x.get(k) is not None], dtype=float) for k in ("call", "server", "draw")]
            print(f"| {name} | {len(t)} | " + " | ".join(f"{np.median(c):.0f} / {np.percentile(c, 95):.0f}" for c in cols)
                  + " |")
    print(flush=True)


async def run(args, url: str, drawings) -> None:
    from playwright.async_api import async_playwright

    async with async_playwright() as p:
        browser = await p.chromium.launch(executable_path=args.chromium, args=ARGS)
        load = [os.getloadavg()[0]]
        single, ctx, page = await user(browser, url, drawings, keep=True, label="1")
        many = await asyncio.gather(*(user(browser, url, drawings, label="many") for _ in range(args.users)))
        load.append(os.getloadavg()[0])
        if args.hints_only:
            print_hints(args, drawings, load, single, many, [], 0)
            await ctx.close()
            await browser.close()
            return
        # one user fits over and over while the others draw
        await draw_all(page, drawings[:1], clear=False)
        stop = asyncio.Event()
        busy = asyncio.create_task(fitter(page, stop, 3.0))
        await asyncio.sleep(1.0)
        others = await asyncio.gather(*(user(browser, url, drawings, label="fit") for _ in range(args.users - 1)))
        stop.set()
        fits_done = await busy
        load.append(os.getloadavg()[0])
        print_hints(args, drawings, load, single, many, others, fits_done)  # before the fits: they may time out
        fits = [await fit_once(page, b) for b in args.budgets]
        drags = []
        for _ in range(3):
            d = await drag_wrist(page)
            print("drag:", [round(v) for v in d])
            drags += d
            await asyncio.sleep(1.5)  # a user lets go, looks, then drags again
        load.append(os.getloadavg()[0])
        await ctx.close()
        await browser.close()
    print(f"load average at the phases' ends {', '.join(f'{v:.2f}' for v in load)}")
    print("\nFit pose, click -> streamed poses on the canvas (page clock; default presets: the counts may end a fit"
          " before its budget)\n")
    print("| budget s | updates | first update ms | longest gap ms | last update ms | refinement ms (server) |\n"
          "|---:|---:|---:|---:|---:|---:|")
    for f in fits:
        print(f"| {f['budget']:.1f} | {f['updates']} | {f['first_ms']:.0f} | {f['max_gap_ms']:.0f} | "
              f"{f['end_ms']:.0f} | {f['refine_ms']:.0f} |")
    if LOST:
        print("\nstrokes without hints (sketch, stroke, last error, strokes, calls sent, applied, same canvas, same page):", LOST)
    d = np.array(drags)
    print(f"\nDragging the wrist: {len(d)} pointer moves -> pose redrawn, median {np.median(d):.0f} ms, "
          f"p95 {np.percentile(d, 95):.0f} ms, max {d.max():.0f} ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", default=None)
    ap.add_argument("--sketches", type=int, default=3)
    ap.add_argument("--users", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--budgets", type=float, nargs="+", default=[1.0, 3.0])
    ap.add_argument("--hints-only", action="store_true", help="measure the hints (1 user, --users at once) only")
    ap.add_argument("--hz", type=float, default=60.0,
                    help="pointer moves a second while drawing and dragging (a mouse: 60-125; 0: as fast as playwright)")
    ap.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium")
    args = ap.parse_args()
    global PACE_S
    PACE_S = 1.0 / args.hz if args.hz > 0 else 0.0
    import torch

    torch.set_num_threads(1)
    from sketchfit.ui.app import launch

    db = load_database(args.db) if args.db else default_database()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    demo = launch(db, "127.0.0.1", port, block=False)
    try:
        asyncio.run(run(args, f"http://127.0.0.1:{port}", sketches(db, args.sketches, args.seed)))
    finally:
        demo.close()


if __name__ == "__main__":
    main()
