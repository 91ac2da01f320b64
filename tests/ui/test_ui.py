"""The sketching interface: handler logic directly, and the real app in headless Chromium.

The browser tests need Debian's ``chromium`` (``.ci/run`` installs it) and
playwright-python (the test extra); they skip with the reason when either is missing.
Screenshots go to ``$SKETCHFIT_SCREENSHOTS`` when set (else the test's temporary folder).
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import densify, figure
from gltf_check import reimported_joints, validate_or_skip

from sketchfit.cli import main as cli_main
from sketchfit.core import skeleton as sk
from sketchfit.database import save_database
from sketchfit.errors import SketchfitError
from sketchfit.formats.records import FitResult
from sketchfit.formats.sketch import Sketch, Stroke
from sketchfit.mocap.load import load_motion
from sketchfit.refine import PSO, Polish, RefineConfig
from sketchfit.retrieval import RetrievalSession
from sketchfit.ui import handlers as H
from sketchfit.ui import live as L
from sketchfit.ui.pages import PageStore

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
# ----------------------------------------------------------------------------- handlers


def test_update_strokes_follows_the_page(db):
    strokes = [densify(s) for s in figure(db, 40)]
    st = H.update_strokes(db, None, strokes[:3])
    ref = RetrievalSession(db, index="exact")
    for s in strokes[:3]:
        ref_top = ref.add_stroke(s)
    assert [c.entry for c in st.state.tops[-1]] == [c.entry for c in ref_top]
    st = H.update_strokes(db, st, strokes[:2])  # undo
    assert st.session.num_strokes == 2 and len(st.state.tops) == 2
    changed = strokes[:1] + [strokes[1] + 5.0]  # the second stroke redrawn
    st = H.update_strokes(db, st, changed)
    fresh = H.update_strokes(db, None, changed)
    assert torch.allclose(st.session.scores(), fresh.session.scores())
    session = st.session
    again = H.update_strokes(db, st, changed, category=db.categories[0])  # another category: a new session
    assert again is st and again.state.category == db.categories[0] and again.session is not session
    with pytest.raises(SketchfitError):
        H.parse_strokes([{"points": [[0, 0], [1, 1]]}] * 8)


def test_an_empty_canvas_shows_whole_figures_spread_where_and_as_large_as_one_may_draw(db):
    """Before: 12 trunks of random poses, every pelvis at one point at one size (a starburst).
    Now a few whole faint figures, each in a box of its own (a large one in the middle, smaller
    beside it), upright in "any", their trunks the torsos (the stroke drawn first)."""
    for category, size in (("any", 720), (db.categories[0], 720), ("any", 1000)):
        pre = H.default_presets().replace(canvas_px=size)
        first = json.loads(H.hints(db, None, category, presets=pre))
        figures, torsos = first["figures"], first["torsos"]
        assert len(figures) == len(torsos) == len(H.START_BOXES) == 3 and first["poses"] == []
        for lines, trunk, box in zip(figures, torsos, H.START_BOXES):
            assert len(lines) == sk.NUM_PARTS and lines[0] == trunk  # a whole figure, the trunk its torso
            pts = np.concatenate([np.asarray(line) for line in lines])
            x0, y0, x1, y1 = np.asarray(box) * size
            assert x0 - 0.1 <= pts[:, 0].min() and pts[:, 0].max() <= x1 + 0.1, (category, box)
            assert y0 - 0.1 <= pts[:, 1].min() and pts[:, 1].max() <= y1 + 0.1, (category, box)
            up = np.asarray(trunk[-1]) - np.asarray(trunk[0])  # head to pelvis, y down
            assert category != "any" or up[1] > 0.8 * np.linalg.norm(up), trunk  # upright (a category: its own)
        pelvis = np.array([t[-1] for t in torsos])
        apart = np.linalg.norm(pelvis[:, None] - pelvis[None], axis=-1)[np.triu_indices(3, 1)]
        assert apart.min() > 0.25 * size  # spread over the canvas, not from one point
        # each its database entry scaled so that a standing body would fill its box's height
        scales = []
        for (entry, joints), box in zip(H.starting_figures(db, category, canvas_px=size), H.START_BOXES):
            image = db.entry_pixels(entry)[0].numpy()
            scale = np.ptp(joints, axis=0) / np.ptp(image, axis=0)
            standing = sk.body_height_m() * db.frame.px_per_m * scale[1]
            assert np.allclose(scale[0], scale[1]) and np.isclose(standing, (box[3] - box[1]) * size), box
            scales.append(scale[1])
        assert max(scales) > 1.8 * min(scales)  # at several sizes
    assert H.torsos(db, "any") == json.loads(H.hints(db, None, "any"))["torsos"]


def test_hints_widen_with_the_match_and_show_torsos_first(db):
    first = json.loads(H.hints(db, None, "any"))
    assert first["poses"] == [] and len(first["torsos"]) == 3 and "trunk" in first["message"]
    st = H.update_strokes(db, None, [densify(s) for s in figure(db, 7)][:4])
    h = json.loads(H.hints(db, st.state))
    assert len(h["poses"]) == 20
    w = [p["w"] for p in h["poses"]]
    assert w == sorted(w, reverse=True) and w[0] == 1.0
    assert all(len(p["lines"]) == 7 for p in h["poses"])
    # the best hint is the entry drawn, laid where it was drawn
    best = np.asarray(h["poses"][0]["lines"][0])
    assert np.abs(best - figure(db, 7)[0]).max() < 8.0  # (its scale is on a 10 % grid)
    assert "arm (right)" in h["message"]


def test_fit_writes_downloads_that_re_import(db, tmp_path):
    # the counts decide, not a budget: the depth alternatives are there however busy the machine is
    counts = RefineConfig(pso=PSO(particles=8, iterations=6), polish=Polish(steps=12))
    small = H.default_presets().replace(refine=counts, alternatives=3)
    st = H.update_strokes(db, None, [densify(s) for s in figure(db, 25)], presets=small)
    *_, last = L.fit_stream(db, st, "pso+grad", None, out_dir=str(tmp_path))
    s = st.state
    assert last.result is s.result is s.fit
    assert s.result.history[-1] >= s.result.history[0]  # the fitness (score and 2D evidence) never drops
    back = load_motion(s.files["bvh"])
    names = back.skeleton.joint_names
    pos = back.joint_positions()[0][[names.index(n) for n in sk.JOINT_NAMES]]
    assert np.allclose(pos, s.result.pose.joints_camera, atol=1e-5)
    sketch = json.loads(Path(s.files["sketch"]).read_text())
    assert [s["part"] for s in sketch["strokes"]] == list(sk.PART_NAMES)
    assert FitResult.from_json(json.loads(Path(s.files["result"]).read_text())).score == s.result.score
    n = len(s.fit.alternatives)
    assert len(H.thumbnails(s)) == n + 1 and n >= 1  # the fitted pose, then its alternatives
    s = H.choose_alternative(st, n, out_dir=str(tmp_path / "alt")).state
    assert s.result.chosen_alternative == n and s.result.score == s.fit.alternatives[-1].score
    assert np.array_equal(s.result.pose.joints_camera, s.fit.alternatives[-1].pose.joints_camera)
    picked = FitResult.from_json(json.loads(Path(s.files["result"]).read_text()))
    assert picked.chosen_alternative == n and len(H.thumbnails(s)) == n + 1  # the same readings
    # the file's alternatives are the other readings of the pose it holds: the fit among them,
    # differing by the limbs the pick flipped
    assert picked.alternatives[0].flipped == s.fit.alternatives[-1].flipped
    assert np.array_equal(picked.alternatives[0].pose.joints_camera, s.fit.pose.joints_camera)
    s = H.choose_alternative(st, 0, out_dir=str(tmp_path / "back")).state  # back to the fit
    assert s.result is s.fit and len(s.undo_poses) == 2  # each pick is an undo step
    with pytest.raises(SketchfitError):
        H.choose_alternative(st, 99)


@pytest.mark.parametrize("free", [False, True])
def test_the_ui_and_sketchfit_fit_give_the_same_result(db, tmp_path, free):
    """The page's fit and the command line's, for the same sketch, method and seed: one Fitter,
    the same candidates and the same pose (the iteration counts decide: no time budget). The
    page's path: its strokes through the page's stroke call, the mode through the page, the fit
    through :func:`~sketchfit.ui.live.fit_stream` (what the Fit button's ``on_fit`` streams)."""
    presets = H.default_presets().replace(refine=RefineConfig(pso=PSO(particles=6, iterations=4),
                                                              polish=Polish(steps=5)), seed=3, alternatives=2)
    store = PageStore(presets)
    page = store.bind("page-uiandcli")
    with page.lock:
        page.new_canvas("any", free, presets)  # what a change of mode does (on_mode)
    payload = {"page": "page-uiandcli", "serial": 1, "strokes": [{"points": densify(s).tolist()}
                                                                 for s in figure(db, 31)]}
    assert "hints" in L.stroke(db, store, payload)
    *_, last = L.fit_stream(db, page, "pso+grad", None, out_dir=str(tmp_path / "ui"))
    assert last.done and last.result is not None, last.error
    db_file = tmp_path / "db.npz"
    save_database(db, db_file)
    sketch = tmp_path / "sketch.json"
    sketch.write_bytes(Path(page.state.files["sketch"]).read_bytes())  # the sketch the page saves
    assert json.loads(sketch.read_text()).get("order", "fixed") == ("free" if free else "fixed")
    (tmp_path / "fit.yaml").write_text(
        "method: pso+grad\nseed: 3\nalternatives: 2\n"
        "refine: {pso: {particles: 6, iterations: 4}, polish: {steps: 5}}\n")
    rc = cli_main(["fit", str(sketch), "--config", str(tmp_path / "fit.yaml"), "--database", str(db_file),
                   "--out", str(tmp_path / "cli"), "--quiet"])
    assert rc == 0
    cli = FitResult.from_json(json.loads((tmp_path / "cli" / "sketch.result.json").read_text()))
    ui = page.state.result
    assert ui is last.result
    assert [c.entry for c in cli.candidates] == [c.entry for c in ui.candidates] and len(ui.candidates) == 20
    assert np.array_equal(cli.pose.euler_xzy_rad, ui.pose.euler_xzy_rad)
    assert np.array_equal(cli.pose.joints_canvas, ui.pose.joints_canvas)
    assert cli.score == ui.score and cli.history == ui.history and cli.parts == ui.parts
    assert [a.flipped for a in cli.alternatives] == [a.flipped for a in ui.alternatives]


def test_loading_and_mirroring_sketches(db):
    payload = json.loads(H.load_payload(json.dumps({"canvas": {"width": 1440, "height": 1440},
                                                    "strokes": [{"part": "trunk",
                                                                 "points": [[700, 300], [720, 900]]}]}), 4))
    assert payload["serial"] == 4 and payload["strokes"][0]["points"] == [[350.0, 150.0], [360.0, 450.0]]
    for bad in (b"{not json", json.dumps({"canvas": {"width": 720}}), b"x" * (H.MAX_UPLOAD_BYTES + 1)):
        with pytest.raises(SketchfitError):
            H.load_payload(bad, 1)
    strokes = [densify(s) for s in figure(db, 3)]
    st = H.update_strokes(db, None, strokes[:4])
    with pytest.raises(SketchfitError, match="free hand"):
        H.mirror_payload(st.state, 1)  # arm_l without arm_r has no fixed-order mirror
    st = H.update_strokes(db, None, strokes)
    m = json.loads(H.mirror_payload(st.state, 2))
    assert [s["part"] for s in m["strokes"]] == list(sk.PART_NAMES)
    assert np.allclose(np.asarray(m["strokes"][3]["points"])[:, 0], 720 - strokes[4][:, 0], atol=0.01)


# ----------------------------------------------------------------------------- the browser

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


#: the test app's presets: refinement counts that never end a fit before its budget (so that a
#: fit streams and can be cancelled), the shipped presets otherwise
LONG = RefineConfig(pso=PSO(iterations=100_000), polish=Polish(steps=100_000))
#: a budget slider up to a minute: the cancel test's fit must still run when the click comes,
#: however slow the machine (a 5 s budget ran out before it on a loaded CI machine)
LONG_BUDGET_S = 60.0


@pytest.fixture(scope="module")
def app_url(db):
    pytest.importorskip("playwright", reason="playwright-python (the test extra) drives the browser")
    if CHROMIUM is None:
        pytest.skip("no chromium binary (apt-get install chromium)")
    from sketchfit.ui.app import launch

    port = _free_port()
    demo = launch(db, "127.0.0.1", port, block=False, presets=H.default_presets().replace(refine=LONG, budget_max_s=LONG_BUDGET_S))
    yield f"http://127.0.0.1:{port}"
    demo.close()


@pytest.fixture(scope="module")
def browser(app_url):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=[
            "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync"])
        yield b
        b.close()


def _shots(tmp_path) -> Path:
    d = Path(os.environ.get("SKETCHFIT_SCREENSHOTS") or tmp_path)
    d.mkdir(parents=True, exist_ok=True)
    return d


S = "window.sketchfit.canvas"  # the canvas script's state (strokes, hints, the shown pose)


def _open(browser, url):
    ctx = browser.new_context(viewport={"width": 1500, "height": 1150}, accept_downloads=True)
    page = ctx.new_page()
    page.goto(url, wait_until="load")
    page.wait_for_function(f"window.sketchfit && {S} && {S}.hintsVersion >= 1", timeout=60000)
    page.wait_for_selector("#sf-fit")
    time.sleep(0.5)  # the page's event wiring settles after its first render
    return ctx, page


def _wait_status(page, text: str, timeout_s: float) -> float:
    """Wait until the status line says ``text``; the seconds it took. On a timeout the failure
    says what the status said instead."""
    t = time.perf_counter()
    try:
        page.wait_for_function(f"document.querySelector('#sf-status').innerText.includes({json.dumps(text)})",
                               timeout=timeout_s * 1000)
    except Exception as e:  # playwright's TimeoutError
        said = page.evaluate("document.querySelector('#sf-status').innerText")
        raise AssertionError(f"the status did not say {text!r} within {timeout_s:.0f} s; it says {said!r}") from e
    return time.perf_counter() - t


def _box(page):
    return page.locator("canvas.sf-ink").bounding_box()


def _draw(page, pts: np.ndarray) -> None:
    box = _box(page)
    page.mouse.move(box["x"] + pts[0][0], box["y"] + pts[0][1])
    page.mouse.down()
    for q in pts[1:]:
        page.mouse.move(box["x"] + q[0], box["y"] + q[1], steps=6)
    page.mouse.up()


_LAYER = """(sel) => { const c = document.querySelector(sel); const d = c.getContext('2d').getImageData(0, 0, 720, 720).data;
  let ink = 0, sum = 0; for (let i = 0; i < d.length; i += 4) { if (d[i + 3] > 0) ink++; sum = (sum * 31 + d[i] + 7 * d[i + 1] + 13 * d[i + 2]) % 1000000007; }
  return [ink, sum]; }"""


_INK_IN = """([x, y, w, h]) => { const d = document.querySelector('canvas.sf-hints').getContext('2d')
  .getImageData(x, y, w, h).data; let n = 0; for (let i = 0; i < d.length; i += 4) { if (d[i] < 235) n++; } return n; }"""


def _version(page) -> int:
    return int(page.evaluate(f"{S}.hintsVersion"))


def _strokes(page) -> int:
    return int(page.evaluate(f"{S}.strokes.length"))


def _wait_hints(page, v: int) -> None:
    """Wait until the hints after version ``v`` are shown; on a timeout the failure says what
    the page holds (its strokes, whether a call is in flight, its errors, its status)."""
    try:
        page.wait_for_function(f"{S}.hintsVersion > {v} && !{S}.inflight", timeout=60000)
    except Exception as e:  # playwright's TimeoutError
        seen = page.evaluate(f"({{strokes: {S}.strokes.length, version: {S}.hintsVersion, inflight: {S}.inflight, "
                             f"errors: {S}.errors, next: document.querySelector('.sf-next') && "
                             "document.querySelector('.sf-next').innerText})")
        raise AssertionError(f"no hints after version {v} within 60 s; the page: {seen}") from e


_GALLERY = """() => { const g = document.querySelector('#sf-alts'); const wrap = g.querySelector('.grid-wrap');
  const w = wrap.getBoundingClientRect(); const title = document.querySelector('#sf-alts-title').getBoundingClientRect();
  return {title_bottom: title.bottom, top: w.top, bottom: w.bottom, images: Array.from(g.querySelectorAll('img')).map((i) => {
    const b = i.getBoundingClientRect(); const f = Math.min(1, b.width / i.naturalWidth, b.height / i.naturalHeight);
    const cell = i.closest('button') || i; const c = cell.getBoundingClientRect();
    return {src: i.src, natural: [i.naturalWidth, i.naturalHeight], drawn: [f * i.naturalWidth, f * i.naturalHeight],
            cell_top: c.top, cell_bottom: c.bottom}; })}; }"""


def _gallery(page, shots: Path, name: str) -> dict:
    """The depth alternatives' gallery once its thumbnails have loaded: each thumbnail drawn at
    its own size (never enlarged, hardly shrunk), whole inside the gallery, under its title;
    screenshotted into ``shots / name``."""
    page.wait_for_function("document.querySelectorAll('#sf-alts img').length > 0 && Array.from("
                           "document.querySelectorAll('#sf-alts img')).every((i) => i.complete && i.naturalWidth)",
                           timeout=60000)
    page.locator("#sf-alts").scroll_into_view_if_needed()
    g = page.evaluate(_GALLERY)
    for im in g["images"]:
        assert im["natural"] == [H.THUMBNAIL_PX] * 2, im
        assert 0.9 * H.THUMBNAIL_PX <= min(im["drawn"]) <= H.THUMBNAIL_PX, im  # not blown up, not cut to a stamp
        assert g["top"] - 1 <= im["cell_top"] and im["cell_bottom"] <= g["bottom"] + 1, (im, g)  # whole: not cut off
    assert g["title_bottom"] <= g["top"] + 1, g  # the title does not lie over the thumbnails
    page.locator("#sf-alts").screenshot(path=str(shots / name))
    return g


@pytest.mark.slow
def test_draw_seven_strokes_fit_and_download_in_a_real_browser(db, browser, app_url, tmp_path):
    shots = _shots(tmp_path)
    ctx, page = _open(browser, app_url)
    parts = figure(db, 60)
    # before the first stroke: a whole faint figure in each box, every box inked (before: one starburst)
    page.locator(".sf-root").screenshot(path=str(shots / "canvas_before_first_stroke.png"))
    assert len(page.evaluate(f"{S}.hints.figures")) == len(H.START_BOXES)
    for box in H.START_BOXES:
        x0, y0, x1, y1 = (round(v * 720) for v in box)
        ink = page.evaluate(_INK_IN, [x0, y0, x1 - x0, y1 - y0])
        assert ink > 300, (box, ink)
    hints_before = page.evaluate(_LAYER, "canvas.sf-hints")
    ink_before = 0
    for k, pts in enumerate(parts):
        v = _version(page)
        _draw(page, pts)
        _wait_hints(page, v)
        hints_now = page.evaluate(_LAYER, "canvas.sf-hints")
        ink = page.evaluate(_LAYER, "canvas.sf-ink")
        assert hints_now[1] != hints_before[1], f"the hint layer did not change after stroke {k + 1}"
        assert ink[0] > ink_before, f"the user's strokes are not all there after stroke {k + 1}"
        assert _strokes(page) == k + 1
        assert page.evaluate(f"{S}.hints.next") == (k + 1 if k < 6 else -1)  # the guide's next part
        hints_before, ink_before = hints_now, ink[0]
        if k + 1 in (1, 4, 7):
            page.locator(".sf-root").screenshot(path=str(shots / f"canvas_after_stroke_{k + 1}.png"))
    assert "All 7 strokes" in page.inner_text(".sf-next")
    # Ctrl+Z undoes the last stroke, Ctrl+Shift+Z brings it back
    v = _version(page)
    page.keyboard.press("Control+z")
    _wait_hints(page, v)
    assert _strokes(page) == 6 and "Next: leg (right)" in page.inner_text(".sf-next")
    assert page.evaluate(_LAYER, "canvas.sf-ink")[0] < ink_before
    v = _version(page)
    page.keyboard.press("Control+Shift+z")
    _wait_hints(page, v)
    assert _strokes(page) == 7 and page.evaluate(_LAYER, "canvas.sf-ink")[0] == ink_before
    page.click("#sf-fit")
    page.wait_for_function("document.querySelector('#sf-status').innerText.includes('ms of')", timeout=60000)
    page.wait_for_function("!document.querySelector('#sf-dl-bvh').hasAttribute('disabled')", timeout=60000)
    assert page.evaluate(f"{S}.fitUpdates") >= 2  # the fit streamed its best pose before the end
    time.sleep(2.0)  # let the 3D view render
    page.locator("#sf-3d").screenshot(path=str(shots / "view3d.png"))
    page.screenshot(path=str(shots / "app_after_fit.png"))
    _gallery(page, shots, "gallery_after_fit.png")
    assert ink_before == page.evaluate(_LAYER, "canvas.sf-ink")[0]  # fitting leaves the strokes alone
    with page.expect_download() as dl:
        page.click("#sf-dl-bvh")
    bvh = tmp_path / "pose.bvh"
    dl.value.save_as(bvh)
    with page.expect_download() as dl:
        page.click("#sf-dl-result")
    res = tmp_path / "pose.result.json"
    dl.value.save_as(res)
    back = load_motion(bvh)
    names = back.skeleton.joint_names
    pos = back.joint_positions()[0][[names.index(n) for n in sk.JOINT_NAMES]]
    result = json.loads(res.read_text())
    assert np.allclose(pos, np.asarray(result["pose"]["joints_camera"]), atol=1e-5)
    assert result["history"][-1] >= result["history"][0]  # the fitness never drops
    assert np.allclose(page.evaluate(f"{S}.fit.joints"), result["pose"]["joints_canvas"], atol=0.01)
    # redraw stroke 4 (arm_l) elsewhere: the server re-scores from there, strokes 5-7 stay
    ink7 = page.evaluate(_LAYER, "canvas.sf-ink")
    page.select_option(".sf-redraw", "3")
    v = _version(page)
    _draw(page, parts[3] + np.array([0.0, 40.0]))
    _wait_hints(page, v)
    assert _strokes(page) == 7 and page.evaluate(_LAYER, "canvas.sf-ink")[1] != ink7[1]
    assert page.input_value(".sf-redraw") == ""
    assert page.evaluate(f"{S}.fit") is None  # the fit was of other strokes
    # the buttons keep page and server in step too; Delete clears
    v = _version(page)
    page.click(".sf-undo")
    _wait_hints(page, v)
    assert _strokes(page) == 6 and "Next: leg (right)" in page.inner_text(".sf-next")
    v = _version(page)
    page.click(".sf-redo")
    _wait_hints(page, v)
    assert _strokes(page) == 7
    v = _version(page)
    page.keyboard.press("Delete")
    _wait_hints(page, v)
    assert _strokes(page) == 0 and page.evaluate(_LAYER, "canvas.sf-ink")[0] == 0
    assert page.evaluate(f"{S}.hints.next") == 0
    # a scribble over the input budget (longer than 10 canvases) is refused, said, and not kept:
    # page and server stay in step, and the next stroke is taken
    errors = page.evaluate(f"{S}.errors")
    _draw(page, np.array([[20.0 + 680 * (k % 2), 100.0 + 8 * k] for k in range(13)]))
    page.wait_for_function(f"{S}.errors > {errors} && !{S}.inflight", timeout=60000)
    assert _strokes(page) == 0 and "long" in page.inner_text(".sf-next")
    assert page.evaluate(_LAYER, "canvas.sf-ink")[0] == 0
    v = _version(page)
    _draw(page, parts[0])
    _wait_hints(page, v)
    assert _strokes(page) == 1 and "Next: shoulder (left)" in page.inner_text(".sf-next")
    ctx.close()


def _view_drawn(page, path: Path, timeout_s: float) -> bool:
    """Screenshot the 3D view into ``path`` until a figure shows in it (over 1 % dark pixels),
    at most ``timeout_s`` seconds; whether one did."""
    end = time.perf_counter() + timeout_s
    while True:
        page.locator("#sf-3d").screenshot(path=str(path))
        if _dark_share(path) > 0.01:
            return True
        if time.perf_counter() > end:
            return False
        time.sleep(0.5)


def _dark_share(path: Path) -> float:
    from PIL import Image

    a = np.asarray(Image.open(path).convert("L"))
    return float((a < 200).mean())


@pytest.mark.slow
def test_a_fit_streams_and_cancels_then_a_dragged_wrist_follows_the_pointer(db, browser, app_url, tmp_path):
    shots = _shots(tmp_path)
    ctx, page = _open(browser, app_url)
    for pts in figure(db, 140, 1.1, (15.0, -10.0)):
        v = _version(page)
        _draw(page, pts)
        _wait_hints(page, v)
    budget = page.locator("#sf-budget input[type=number]")
    budget.fill(f"{LONG_BUDGET_S:g}")
    budget.press("Enter")
    time.sleep(0.3)
    page.click("#sf-fit")
    page.wait_for_function(f"{S}.fitUpdates >= 2 && {S}.fit && {S}.fit.running", timeout=60000)
    _wait_status(page, "score", 10)
    page.locator(".sf-root").screenshot(path=str(shots / "fit_in_progress.png"))
    page.click("#sf-cancel")
    took = _wait_status(page, "cancelled", 30)
    assert took < LONG_BUDGET_S / 4  # it stopped when asked, long before its budget
    page.wait_for_function(f"{S}.fit && !{S}.fit.running", timeout=60000)
    page.wait_for_function("!document.querySelector('#sf-dl-result').hasAttribute('disabled')", timeout=60000)
    with page.expect_download() as dl:
        page.click("#sf-dl-result")
    cancelled = json.loads(Path(dl.value.path()).read_text())
    assert cancelled["stopped"] is True and len(cancelled["pose"]["joints_canvas"]) == 16  # the pose kept
    # a figure is drawn in the 3D view (software WebGL: seconds on a busy machine)
    assert _view_drawn(page, shots / "view3d_cancelled.png", 60.0)

    # drag the left wrist: it follows the pointer, the pelvis, the head and the other limbs stay
    shown = _gallery(page, shots, "gallery_cancelled.png")
    page.locator("canvas.sf-ink").scroll_into_view_if_needed()
    before = np.asarray(page.evaluate(f"{S}.fit.joints"))
    w = sk.JOINT_INDEX["wrist_l"]
    target = before[w] + np.array([28.0, -22.0])
    box = _box(page)
    page.mouse.move(box["x"] + before[w][0], box["y"] + before[w][1])
    page.mouse.down()
    page.mouse.move(box["x"] + target[0], box["y"] + target[1], steps=12)
    page.mouse.up()
    page.wait_for_function(f"!{S}.drag", timeout=60000)
    after = np.asarray(page.evaluate(f"{S}.fit.joints"))
    assert np.linalg.norm(after[w] - target) <= 2.0
    still = [sk.JOINT_INDEX[n] for n in ("pelvis", "head", "neck", "chest", "shoulder_l", "shoulder_r", "elbow_r",
                                          "wrist_r", "hip_l", "knee_l", "ankle_l", "hip_r", "knee_r", "ankle_r")]
    assert np.abs(after[still] - before[still]).max() <= 1.0
    page.wait_for_function("document.querySelector('#sf-status').innerText.includes('moved')", timeout=60000)
    time.sleep(1.5)
    page.screenshot(path=str(shots / "after_drag.png"))
    # the gallery follows the drag: the dragged pose (before: the pose before the drag stayed
    # there) and the depth alternatives found for it
    moved_gallery = _gallery(page, shots, "gallery_after_drag.png")
    assert moved_gallery["images"][0]["src"] != shown["images"][0]["src"]
    page.locator("canvas.sf-ink").scroll_into_view_if_needed()
    box = _box(page)
    # the downloads follow the drag: the GLB's skeleton nodes at the result's joints
    with page.expect_download() as dl:
        page.click("#sf-dl-result")
    moved = json.loads(Path(dl.value.path()).read_text())
    assert np.allclose(moved["pose"]["joints_canvas"], after, atol=0.01)
    with page.expect_download() as dl:
        page.click("#sf-dl-glb")
    glb = tmp_path / "pose.glb"
    dl.value.save_as(glb)
    assert np.abs(reimported_joints(glb) - np.asarray(moved["pose"]["joints_camera"])).max() < 1e-4
    report = validate_or_skip(glb)
    if report is not None:
        assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
        (shots / "gltf_validator_report.json").write_text(json.dumps(report, indent=1))
    # Ctrl+Z restores the pose before the drag; click a joint to lock it
    page.keyboard.press("Control+z")
    page.wait_for_function(f"{S}.fit && Math.abs({S}.fit.joints[{w}][0] - {before[w][0]}) < 0.02", timeout=60000)
    assert np.abs(np.asarray(page.evaluate(f"{S}.fit.joints")) - before).max() <= 0.02
    e = sk.JOINT_INDEX["elbow_l"]
    page.mouse.click(box["x"] + before[e][0], box["y"] + before[e][1])
    page.wait_for_function(f"{S}.fit && {S}.fit.locked.includes({e})", timeout=60000)
    # redo the drag and pick the dragged pose's first alternative: the gallery keeps its order,
    # the pick shown in its slot and the dragged pose, in slot 0, drawn as an alternative of it
    assert len(moved_gallery["images"]) >= 2  # the dragged pose and at least one alternative found
    page.keyboard.press("Control+Shift+z")
    page.wait_for_function(f"document.querySelector('#sf-alts img').src == {json.dumps(moved_gallery['images'][0]['src'])}",
                           timeout=60000)
    page.locator("#sf-alts button.thumbnail-item").nth(1).click()
    _wait_status(page, "alternative 1", 60)
    page.wait_for_function(f"document.querySelector('#sf-alts img').src != {json.dumps(moved_gallery['images'][0]['src'])}",
                           timeout=60000)
    picked = _gallery(page, shots, "gallery_after_pick.png")
    assert len(picked["images"]) == len(moved_gallery["images"])
    assert all(a["src"] != b["src"] for a, b in zip(picked["images"][:2], moved_gallery["images"][:2]))
    ctx.close()


@pytest.mark.slow
def test_two_users_do_not_see_each_others_strokes(db, browser, app_url):
    (ca, a), (cb, b) = _open(browser, app_url), _open(browser, app_url)
    fa, fb = figure(db, 10), figure(db, 300, 1.0, (40.0, 0.0))
    for k in range(3):  # interleaved: A draws three strokes, B two
        va = _version(a)
        _draw(a, fa[k])
        if k < 2:
            vb = _version(b)
            _draw(b, fb[k])
            b.wait_for_function(f"document.querySelector('.sf-root').dataset.hints > {vb}", timeout=60000)
        a.wait_for_function(f"document.querySelector('.sf-root').dataset.hints > {va}", timeout=60000)
    assert "(3/7" in a.inner_text(".sf-next") and "(2/7" in b.inner_text(".sf-next")
    assert _strokes(a) == 3 and _strokes(b) == 2
    ca.close()
    cb.close()


def test_a_saved_sketch_loads_back_and_a_malformed_one_shows_an_error(browser, app_url, tmp_path):
    ctx, page = _open(browser, app_url)
    example = sorted((Path(__file__).resolve().parents[2] / "examples").glob("*.json"))[0]
    v = _version(page)
    page.locator("input[type=file]").first.set_input_files(str(example))
    page.wait_for_function(f"document.querySelector('.sf-root').dataset.hints > {v}", timeout=60000)
    page.wait_for_function("document.querySelector('.sf-root').dataset.strokes == 7", timeout=60000)
    assert "All 7 strokes" in page.inner_text(".sf-next")
    bad = tmp_path / "bad.json"
    bad.write_text('{"canvas": {"width": 720, "height": 720}, "strokes": [{"part": "tail", "points": [[1, 2]]}]}')
    with pytest.raises(SketchfitError) as err:  # the message the page must show: the loader's own
        H.load_payload(bad.read_bytes(), 1)
    assert "unknown part 'tail'" in str(err.value)  # (the fault planted is the one it reports)
    page.locator("input[type=file]").first.set_input_files(str(bad))
    _wait_status(page, "Could not load", 60)
    status = " ".join(page.inner_text("#sf-status").split())
    assert f"Could not load the sketch: {err.value}" in status, status
    ctx.close()


def test_free_hand_strokes_get_their_parts(db):
    strokes = [densify(s) for s in figure(db, 90)]
    order = [0, 5, 3, 1, 6, 2, 4]
    st = None
    for n in range(1, 8):
        st = H.update_strokes(db, st, [strokes[k] for k in order[:n]], free=True)
    h = json.loads(H.hints(db, st.state))
    assert sorted(h["parts"]) == list(range(7)) and len(h["poses"]) == 20
    mirror = {k: sk.PART_MIRROR[k] for k in range(7)}
    right = sum(got in (k, mirror[k]) for k, got in zip(order, h["parts"]))
    assert right >= 6  # clean strokes: their own part or its mirror twin
    assert "All 7 strokes" in h["message"]
    st = H.update_strokes(db, st, [strokes[k] for k in order[:3]], free=True)  # back to three strokes
    assert "3 strokes:" in json.loads(H.hints(db, st.state))["message"]
    m = json.loads(H.mirror_payload(st.state, 3))  # free hand mirrors any subset
    assert len(m["strokes"]) == 3


# ----------------------------------------------------------------------------- the API (gradio_client)


@pytest.fixture(scope="module")
def api_url(db):
    from sketchfit.ui.app import launch

    port = _free_port()
    demo = launch(db, "127.0.0.1", port, block=False)
    yield f"http://127.0.0.1:{port}/"
    demo.close()


def test_the_app_works_through_gradio_api_routes(db, api_url, tmp_path):
    """Load a sketch file, add strokes, fit, through ``gradio_client`` (the app's API routes).
    Before: the props named ``load`` and ``hints`` clashed with Gradio's own event attributes
    and even loading a valid sketch failed with "Object of type method is not JSON serializable"."""
    from gradio_client import Client, handle_file

    from sketchfit.formats.sketchfile import save_sketch

    client = Client(api_url, verbose=False)
    parts = figure(db, 60)
    sketch = Sketch(720, 720, [Stroke(name, p) for name, p in zip(sk.PART_NAMES, parts)])
    path = tmp_path / "s.json"
    save_sketch(sketch, path)
    html, status = client.predict(handle_file(str(path)), api_name="/on_upload")
    assert status == ""  # loaded: the page would now send these strokes back
    strokes = json.dumps({"strokes": [np.asarray(p).tolist() for p in parts]})
    client.predict("any", False, strokes, api_name="/on_strokes")
    status = client.predict("none", 1.0, api_name="/on_fit")[0]
    out = client.predict(api_name="/on_fit_shown")  # what the Fit button's chain shows after the fit
    glb = out[0]
    assert "score" in status.lower() and Path(glb).stat().st_size > 1000, status
    # outputs: the 3D view, the gallery, then the downloads BVH, GLB, sketch, result, the character
    result_file = out[5]["value"] if isinstance(out[5], dict) else out[5]  # a DownloadButton update
    result = json.loads(Path(result_file).read_text())
    assert len(result["pose"]["joints_canvas"]) == 16
    # a bad payload (NaN) is refused (a warning to the page) and the user's strokes stay as they were
    client.predict("any", False, '{"strokes": [[[1, 2], [NaN, 3]]]}', api_name="/on_strokes")
    client.predict("none", 1.0, api_name="/on_fit")
    again = client.predict(api_name="/on_fit_shown")
    again_file = again[5]["value"] if isinstance(again[5], dict) else again[5]
    assert json.loads(Path(again_file).read_text())["pose"] == result["pose"]


@pytest.mark.slow
def test_fits_leave_no_components_behind(db, api_url):
    """Issue 23's soak: every fit used to leave one ``Model3D`` and one ``Gallery`` alive (the
    ``gr.skip()`` prop updates of the streaming fit built a new component per session each time;
    2.6 MiB a minute under 50 pages). The Fit button's chain gives those components values only:
    fitting again and again keeps the count of live ones where it was."""
    import gc

    import gradio as gr
    from gradio_client import Client

    def alive() -> tuple[int, int]:
        gc.collect()
        objs = gc.get_objects()
        return sum(isinstance(o, gr.Model3D) for o in objs), sum(isinstance(o, gr.Gallery) for o in objs)

    client = Client(api_url, verbose=False)
    client.predict("any", False, json.dumps({"strokes": [np.asarray(p).tolist() for p in figure(db, 90)]}),
                   api_name="/on_strokes")

    def fit_chain():  # what the page runs on a click of Fit
        client.predict(api_name="/on_fit_view")
        status = client.predict("none", 1.0, api_name="/on_fit")[0]
        shown = client.predict(api_name="/on_fit_shown")
        assert "score" in status and Path(shown[0]).stat().st_size > 1000, status

    fit_chain()
    first = alive()
    for _ in range(4):
        fit_chain()
    assert alive() == first


def test_every_api_route_works_with_plain_http_and_bodies_are_bounded(db, api_url):
    """``/gradio_api/call/...`` as curl uses it (before: "Object of type partial is not JSON
    serializable": gr.HTML took the canvas script's quoted prop names for custom events), and a
    20 MB body refused with 413 before anything parses it (before: read, parsed and held)."""
    import urllib.request

    from sketchfit.ui.limits import MAX_REQUEST_BYTES

    def post(path, body: bytes):
        req = urllib.request.Request(api_url + "gradio_api/" + path, data=body, method="POST",
                                     headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=60) as r:
                return r.status, r.read()
        except urllib.error.HTTPError as e:
            return e.code, e.read()

    strokes = json.dumps({"strokes": [np.asarray(p).tolist() for p in figure(db, 60)]})
    status, body = post("call/on_strokes", json.dumps({"data": ["any", False, strokes]}).encode())
    assert status == 200
    with urllib.request.urlopen(f"{api_url}gradio_api/call/on_strokes/{json.loads(body)['event_id']}",
                                timeout=60) as r:
        events = r.read().decode()
    assert "event: complete" in events and "hint_data" in events, events[:300]
    status, body = post("call/on_fit", json.dumps({"data": ["none", 1.0]}).encode())
    assert status == 200
    with urllib.request.urlopen(f"{api_url}gradio_api/call/on_fit/{json.loads(body)['event_id']}", timeout=60) as r:
        events = r.read().decode()
    assert "event: complete" in events and "event: error" not in events, events[-300:]
    status, body = post("component_server", b"x" * (MAX_REQUEST_BYTES + 2**20))
    assert status == 413 and "at most" in json.loads(body)["error"]
    status, body = post("call/on_strokes", json.dumps({"data": ["any", False, strokes]}).encode())
    assert status == 200
    # read to its end: an event still running when the next test builds an app would construct its
    # gr.HTML update inside that app's Blocks (Gradio's block context is one for the process)
    with urllib.request.urlopen(f"{api_url}gradio_api/call/on_strokes/{json.loads(body)['event_id']}",
                                timeout=60) as r:
        assert "event: complete" in r.read().decode()


def test_the_page_id_is_128_random_bits_and_a_login_guards_the_direct_calls(db, tmp_path):
    """Before: ``Math.random()`` + ``Date.now()`` (about 52 bits, not cryptographic) wherever
    ``crypto.randomUUID`` is missing (plain HTTP on a non-localhost name)."""
    import re
    import urllib.request

    from sketchfit.ui.app import launch, read_auth
    from sketchfit.ui.layout import canvas_js

    js = canvas_js()
    assert "Math.random" not in js and "randomUUID" not in js
    assert re.search(r"const page = .*crypto\.getRandomValues\(new Uint8Array\(16\)\)", js, re.S)
    users = tmp_path / "users.txt"
    users.write_text("# who may draw\nann:s3cret\n")
    assert read_auth(users) == [("ann", "s3cret")]
    port = _free_port()
    demo = launch(db, "127.0.0.1", port, block=False, auth=read_auth(users))
    try:
        body = json.dumps({"session_hash": "x", "component_id": 1, "fn_name": "stroke",
                           "data": {"page": "page-aaaaaaaa", "strokes": []}}).encode()
        req = urllib.request.Request(f"http://127.0.0.1:{port}/gradio_api/component_server", data=body,
                                     method="POST", headers={"Content-Type": "application/json"})
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(req, timeout=30)
        assert e.value.code in (401, 403)
    finally:
        demo.close()


@pytest.mark.slow
def test_a_stroke_drawn_far_off_the_canvas_is_refused_and_page_and_server_keep_the_same_strokes(
        db, browser, app_url, tmp_path):
    """Before: a stroke more than a canvas outside it (the mouse in a wide window) was an HTTP
    500; the page kept it, the server had dropped every stroke, and Fit said "draw at least one
    stroke first" with seven strokes drawn."""
    ctx = browser.new_context(viewport={"width": 2600, "height": 1150}, accept_downloads=True)
    page = ctx.new_page()
    page.goto(app_url, wait_until="load")
    page.wait_for_function(f"window.sketchfit && {S} && {S}.hintsVersion >= 1", timeout=60000)
    page.wait_for_selector("#sf-fit")
    time.sleep(0.5)
    parts = figure(db, 60)
    for pts in parts:
        v = _version(page)
        _draw(page, pts)
        _wait_hints(page, v)
    drawn = page.evaluate(f"{S}.strokes.map((s) => s.points)")
    page.select_option(".sf-redraw", "0")  # redraw the trunk: from the canvas to 1,700 px right of it
    v, errors = _version(page), page.evaluate(f"{S}.errors")
    _draw(page, np.array([[360.0, 200.0], [900.0, 300.0], [1500.0, 380.0], [2440.0, 420.0]]))
    page.wait_for_function(f"{S}.errors > {errors} && !{S}.inflight", timeout=60000)
    assert "outside" in page.evaluate(f"{S}.lastError") and "not kept" in page.inner_text(".sf-next")
    assert page.evaluate(f"{S}.strokes.map((s) => s.points)") == drawn  # the page went back to what it had
    page.locator(".sf-root").screenshot(path=str(_shots(tmp_path) / "far_off_stroke_refused.png"))
    page.click("#sf-fit")  # the server has the same seven strokes: the fit runs on them
    page.wait_for_function("document.querySelector('#sf-status').innerText.includes('ms of')", timeout=60000)
    page.wait_for_function("!document.querySelector('#sf-dl-sketch').hasAttribute('disabled')", timeout=60000)
    with page.expect_download() as dl:
        page.click("#sf-dl-sketch")
    path = tmp_path / "sketch.json"
    dl.value.save_as(path)
    sent = json.loads(path.read_text())["strokes"]
    assert len(sent) == 7
    for got, want in zip(sent, drawn):
        assert np.allclose(np.asarray(got["points"]), np.asarray(want), atol=0.01)
    assert _version(page) >= v
    ctx.close()


@pytest.mark.slow
def test_your_character_a_bvh_rig_is_posed_in_the_3d_view_and_downloads_in_its_own_hierarchy(
        db, browser, app_url, tmp_path):
    """Upload a BVH character (Z-up, centimetres, Bandai-style names: mapped by its names), draw,
    fit and drag: the 3D view shows the character, its download re-imports with bvhio with the
    rig's own hierarchy, and its bones point where the fit's do, after the fit and after the drag."""
    from bvh_check import bvhio_positions
    from rigs import BANDAI, Z_UP, humanoid, write_bvh_rig

    from sketchfit.rig import bone_errors_deg, load_rig, map_rig
    from sketchfit.rig.transfer import canonical_world

    bvhio = pytest.importorskip("bvhio", reason="the independent BVH reader (test extra)")
    shots = _shots(tmp_path)
    rig_file = write_bvh_rig(tmp_path / "hero.bvh", *humanoid(BANDAI, arms_down_deg=30.0), frame=Z_UP, unit_m=0.01)
    mapping = map_rig(load_rig(rig_file))
    ctx, page = _open(browser, app_url)
    page.locator("input[type=file][accept*='.bvh']").set_input_files(str(rig_file))
    _wait_status(page, "Your character", 60)
    status = " ".join(page.inner_text("#sf-status").split())
    assert "hero" in status and "share their chain's bend" in status, status
    assert _view_drawn(page, shots / "character_rest.png", 60.0)  # the character at rest, before any fit
    for pts in figure(db, 60):
        v = _version(page)
        _draw(page, pts)
        _wait_hints(page, v)
    page.click("#sf-fit")
    _wait_status(page, "ms of", 60)
    page.wait_for_function("!document.querySelector('#sf-dl-character').hasAttribute('disabled')", timeout=60000)
    assert "BVH" in page.inner_text("#sf-dl-character")
    time.sleep(2.0)
    assert _view_drawn(page, shots / "character_posed.png", 60.0)
    page.screenshot(path=str(shots / "character_app_after_fit.png"))

    def downloaded(tag: str) -> tuple[Path, dict]:
        with page.expect_download() as dl:
            page.click("#sf-dl-character")
        posed = tmp_path / f"posed_{tag}.bvh"
        dl.value.save_as(posed)
        with page.expect_download() as dl:
            page.click("#sf-dl-result")
        return posed, json.loads(Path(dl.value.path()).read_text())

    def check(posed: Path, result: dict) -> float:
        root = bvhio.readAsHierarchy(str(posed))  # the rig's hierarchy, names and parents, in bvhio's reading
        joints = [j for j, _, _ in root.layout()]
        names = [j.Name for j in joints]
        rig_names = [n for n, e in zip(mapping.rig.joint_names, mapping.rig.end_sites) if not e]
        assert names == rig_names
        parent = {j.Name: (j.Parent.Name if j.Parent is not None else None) for j in joints}
        for n, p in zip(mapping.rig.joint_names, mapping.rig.parents):
            if n in parent:
                assert parent[n] == (mapping.rig.joint_names[p] if p >= 0 else None)
        pos, _ = bvhio_positions(posed, np.array([0]))
        pts = mapping.points(np.stack([pos[n][0] for n in mapping.rig.joint_names]))
        target, _ = canonical_world(np.asarray(result["pose"]["joint_rotations"]))
        return float(bone_errors_deg(pts, target).max())

    posed, result = downloaded("fit")
    assert check(posed, result) < 1.0
    # a drag: the character and its download follow
    before = np.asarray(page.evaluate(f"{S}.fit.joints"))
    w = sk.JOINT_INDEX["wrist_r"]
    box = _box(page)
    page.mouse.move(box["x"] + before[w][0], box["y"] + before[w][1])
    page.mouse.down()
    page.mouse.move(box["x"] + before[w][0] - 30, box["y"] + before[w][1] - 25, steps=12)
    page.mouse.up()
    page.wait_for_function(f"!{S}.drag", timeout=60000)
    _wait_status(page, "moved", 60)
    time.sleep(1.5)
    assert _view_drawn(page, shots / "character_dragged.png", 60.0)
    posed2, moved = downloaded("drag")
    assert moved["pose"]["joint_rotations"] != result["pose"]["joint_rotations"]
    assert check(posed2, moved) < 1.0
    assert posed2.read_text() != posed.read_text()
    ctx.close()
