"""Screenshots of the app as a new user finds it, for a person to look at.

    python scripts/screenshot_ui.py [--out /tmp/ui_shots] [--entry 60] [--budget 3] [--category walk ...] [--db FILE]

Starts the app on the default database or ``--db`` (headless Chromium, Debian's ``chromium`` through
playwright), and writes under ``--out``: ``canvas_empty.png`` (the starting figures before
the first stroke; ``canvas_empty_<category>.png`` for each ``--category``), then draws the
database entry ``--entry`` (counted from the middle, as the tests' ``figure``) stroke by
stroke, fits it with the page's default method and ``--budget`` seconds, and writes
``app_after_fit.png`` and ``gallery_after_fit.png``; drags the left wrist and writes
``app_after_drag.png`` and ``gallery_after_drag.png``; picks the second thumbnail and writes
``gallery_after_pick.png``. Prints each gallery's thumbnails: their own size and the size
drawn, and how long the gallery took to follow the drag.
"""

from __future__ import annotations

import argparse
import json
import shutil
import socket
import time
from pathlib import Path

import numpy as np

from sketchfit.core import skeleton as sk
from sketchfit.database.store import default_database, load_database
from sketchfit.render.frames import CanvasFrame
from sketchfit.ui.app import launch

S = "window.sketchfit.canvas"
_IMAGES = """() => Array.from(document.querySelectorAll('#sf-alts img')).map((i) => {
  const b = i.getBoundingClientRect(); const f = Math.min(1, b.width / i.naturalWidth, b.height / i.naturalHeight);
  return [i.src, i.naturalWidth, Math.round(f * i.naturalWidth)]; })"""


def _gallery(page, out: Path, name: str) -> list:
    page.wait_for_function("Array.from(document.querySelectorAll('#sf-alts img')).every((i) => i.complete)",
                           timeout=60000)
    page.locator("#sf-alts").scroll_into_view_if_needed()
    page.locator("#sf-alts").screenshot(path=str(out / name))
    images = page.evaluate(_IMAGES)
    print(f"{name}: {len(images)} thumbnails, " + ", ".join(f"{n} px drawn at {d} px" for _, n, d in images))
    return images


def _draw(page, pts: np.ndarray) -> None:
    page.locator("canvas.sf-ink").scroll_into_view_if_needed()
    box = page.locator("canvas.sf-ink").bounding_box()
    v = page.evaluate(f"{S}.hintsVersion")
    page.mouse.move(box["x"] + pts[0][0], box["y"] + pts[0][1])
    page.mouse.down()
    for q in pts[1:]:
        page.mouse.move(box["x"] + q[0], box["y"] + q[1], steps=6)
    page.mouse.up()
    page.wait_for_function(f"{S}.hintsVersion > {v} && !{S}.inflight", timeout=60000)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("/tmp/ui_shots"))
    ap.add_argument("--entry", type=int, default=60)
    ap.add_argument("--budget", type=float, default=3.0)
    ap.add_argument("--category", action="append", default=[])
    ap.add_argument("--db", help="a database file (default: the default database)")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    args.out.mkdir(parents=True, exist_ok=True)
    db = load_database(args.db) if args.db else default_database()
    e = db.num_entries // 2 + args.entry
    px = CanvasFrame(scale=1.2, image=db.frame).place(db.entry_pixels(e)[0].numpy())
    parts = [px[[sk.JOINT_INDEX[c] for c in chain]] for _, chain in sk.PARTS]
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    demo = launch(db, "127.0.0.1", port, block=False)
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=shutil.which("chromium"), args=[
                "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                "--disable-component-update", "--disable-sync"])
            page = browser.new_page(viewport={"width": 1500, "height": 1150})
            page.goto(f"http://127.0.0.1:{port}", wait_until="load")
            page.wait_for_function(f"window.sketchfit && {S} && {S}.hintsVersion >= 1", timeout=60000)
            time.sleep(1.0)
            page.locator(".sf-root").screenshot(path=str(args.out / "canvas_empty.png"))
            for cat in args.category:
                v = page.evaluate(f"{S}.hintsVersion")
                page.get_by_label("Category").click()
                page.get_by_role("option", name=cat, exact=True).click()
                page.wait_for_function(f"{S}.hintsVersion > {v}", timeout=60000)
                time.sleep(0.5)
                page.locator(".sf-stack").screenshot(path=str(args.out / f"canvas_empty_{cat}.png"))
            if args.category:  # back to "any" for the fit
                page.get_by_label("Category").click()
                page.get_by_role("option", name="any", exact=True).click()
                time.sleep(1.0)
            for pts in parts:
                _draw(page, pts)
            budget = page.locator("#sf-budget input[type=number]")
            budget.fill(f"{args.budget:g}")
            budget.press("Enter")
            time.sleep(0.3)
            page.click("#sf-fit")
            page.wait_for_function("document.querySelector('#sf-status').innerText.includes('ms of')", timeout=90000)
            page.wait_for_function("!document.querySelector('#sf-dl-bvh').hasAttribute('disabled')", timeout=60000)
            time.sleep(2.5)
            page.screenshot(path=str(args.out / "app_after_fit.png"))
            fitted = _gallery(page, args.out, "gallery_after_fit.png")
            page.locator("canvas.sf-ink").scroll_into_view_if_needed()
            box = page.locator("canvas.sf-ink").bounding_box()
            joints = np.asarray(page.evaluate(f"{S}.fit.joints"))
            w = joints[sk.JOINT_INDEX["wrist_l"]]
            page.mouse.move(box["x"] + w[0], box["y"] + w[1])
            page.mouse.down()
            page.mouse.move(box["x"] + w[0] + 40, box["y"] + w[1] - 50, steps=12)
            t0 = time.perf_counter()
            page.mouse.up()
            page.wait_for_function(f"document.querySelector('#sf-alts img').src != {json.dumps(fitted[0][0])}",
                                   timeout=60000)
            print(f"the gallery followed the drag {time.perf_counter() - t0:.2f} s after the pointer came up")
            time.sleep(1.0)
            page.screenshot(path=str(args.out / "app_after_drag.png"))
            dragged = _gallery(page, args.out, "gallery_after_drag.png")
            if len(dragged) > 1:
                page.locator("#sf-alts button.thumbnail-item").nth(1).click()
                page.wait_for_function(f"document.querySelector('#sf-alts img').src != {json.dumps(dragged[0][0])}",
                                       timeout=60000)
                time.sleep(1.0)
                _gallery(page, args.out, "gallery_after_pick.png")
            browser.close()
    finally:
        demo.close()


if __name__ == "__main__":
    main()
