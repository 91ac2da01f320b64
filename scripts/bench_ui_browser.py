"""Hint latency as a user sees it: mouse-up -> hint layer redrawn, in a real browser.

Serves the app (default database unless ``--db``) on 127.0.0.1, opens Debian's chromium
through playwright-python (``executable_path``, headless), and draws ``--sketches``
different seven-stroke sketches (hand-drawn-looking strokes of random database entries)
with real mouse events, waiting for each stroke's hints before the next. The page's own
clock times each stroke: ``pointerup`` on the ink canvas to the moment the canvas script
has redrawn the hint layer (its ``data-hints`` counter changes, set after drawing). Runs
once with one user and once with ``--users`` users drawing at the same time (one browser
context each). Prints median / p95 / max per run, the strokes whose hints never came
(within 10 s), and the machine's load.

    python scripts/bench_ui_browser.py [--db FILE] [--sketches 3] [--users 4]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import os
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
  window.__sf = { up: 0, hints: [] };
  ink.addEventListener('pointerup', () => { window.__sf.up = performance.now(); }, true);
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


async def user(browser, url: str, drawings: list[list[np.ndarray]]) -> list[float]:
    ctx = await browser.new_context(viewport={"width": 1400, "height": 1100})
    page = await ctx.new_page()
    await page.goto(url, wait_until="load")
    await page.wait_for_function("document.querySelector('.sf-root') && +document.querySelector('.sf-root').dataset.hints >= 1",
                                 timeout=60000)
    await asyncio.sleep(0.5)
    await page.evaluate(WATCH)
    box = await page.locator("canvas.sf-ink").bounding_box()
    out = []
    for strokes in drawings:
        for pts in strokes:
            seen = await page.evaluate("window.__sf.hints.length")
            await page.mouse.move(box["x"] + pts[0][0], box["y"] + pts[0][1])
            await page.mouse.down()
            for q in pts[1:]:
                await page.mouse.move(box["x"] + q[0], box["y"] + q[1])
            await page.mouse.up()
            try:
                await page.wait_for_function(f"window.__sf.hints.length > {seen}", timeout=10000)
            except PlaywrightTimeout:  # no hints for this stroke: counted, not timed
                out.append(math.nan)
                continue
            up, redrawn = await page.evaluate("[window.__sf.up, window.__sf.hints[window.__sf.hints.length - 1]]")
            out.append(redrawn - up)
        seen = await page.evaluate("window.__sf.hints.length")
        await page.locator(".sf-clear").click()
        with contextlib.suppress(PlaywrightTimeout):
            await page.wait_for_function(f"window.__sf.hints.length > {seen}", timeout=10000)
    await ctx.close()
    return out


def row(label: str, ms: list[float]) -> str:
    a = np.array(ms)
    lost, a = int(np.isnan(a).sum()), a[~np.isnan(a)]
    return (f"| {label} | {len(a) + lost} | {lost} | {statistics.median(a):.0f} | {np.percentile(a, 95):.0f} | "
            f"{a.max():.0f} |")


async def run(args, url: str, drawings) -> None:
    from playwright.async_api import async_playwright

    async with async_playwright() as p:
        browser = await p.chromium.launch(executable_path=args.chromium, args=ARGS)
        single = await user(browser, url, drawings)
        many = await asyncio.gather(*(user(browser, url, drawings) for _ in range(args.users)))
        await browser.close()
    print(f"mouse-up -> hints redrawn, measured in the page; {len(drawings)} seven-stroke sketches per user; "
          f"load average {os.getloadavg()[0]:.2f}\n")
    print("| users | strokes | no hints within 10 s | median ms | p95 ms | max ms |\n|---|---:|---:|---:|---:|---:|")
    print(row("1", single))
    print(row(f"{args.users} at once (all strokes)", [v for m in many for v in m]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", default=None)
    ap.add_argument("--sketches", type=int, default=3)
    ap.add_argument("--users", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium")
    args = ap.parse_args()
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
