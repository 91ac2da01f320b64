"""The Gradio page of the sketching interface: :func:`build_app` lays it out (:func:`page_layout`)
and wires it (:func:`wire_sketch`, :func:`wire_fit`, :func:`wire_pose`, :func:`wire_character`:
thin adapters from Gradio's events to :mod:`sketchfit.ui.handlers` and :mod:`sketchfit.ui.live`).

Layout: the stroke canvas (``canvas.js`` inside a ``gr.HTML``: the page keeps the strokes,
the server sends the hint layer) with undo / redo / clear, and under it the depth
alternatives of the pose shown (a row of thumbnails to pick from); beside it the category,
free-hand mode, mirror, loading a sketch file, the fitting method and budget, "Fit pose",
the 3D view of the result (the user's character once one is uploaded: "Your character") and
the downloads (BVH, GLB, sketch JSON, result JSON, the pose on the character in its own format). Every page load has its own state. The canvas size, the methods offered and the
budget slider come from the presets (:mod:`sketchfit.ui.presets`); the strokes' colours
from the one palette (:mod:`sketchfit.render.palette`).
"""

from __future__ import annotations

import functools
import json
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("GRADIO_ANALYTICS_ENABLED", "False")

import gradio as gr  # noqa: E402

from ..core import skeleton as sk  # noqa: E402
from ..database.table import PoseDatabase  # noqa: E402
from ..errors import SketchfitError  # noqa: E402
from . import handlers as H  # noqa: E402
from . import live as L  # noqa: E402
from .markup import canvas_js, page_html  # noqa: E402
from .pages import Page, PageStore  # noqa: E402
from .presets import UIPresets, default_presets  # noqa: E402

#: the depth alternatives' gallery: thumbnails in a row (the presets offer four readings)
GALLERY_COLUMNS = 4

#: the 3D view's camera: (azimuth, elevation, distance) in Gradio's Model3D terms; the sketch's view
VIEW_CAMERA = (90.0, 90.0, 3.4)

@functools.cache
def rest_view() -> str:
    """A GLB of the rest pose on its floor (the 3D view before any fit), written once per process."""
    import numpy as np

    from ..render.mannequin import write_glb

    folder = Path(tempfile.mkdtemp(prefix="sketchfit-view-"))
    return str(write_glb(folder / "rest.glb", np.zeros((sk.NUM_JOINTS, 3)), floor=True, animation=False))


def fit_processes(db: PoseDatabase, size: int):
    """Fitting processes for the database's file (started in the background now), or None: the
    database has no file (built in memory) or ``size`` is 0; fits then run in threads."""
    import threading

    from .fitproc import FitProcesses

    path = db.info.get("path")
    if size <= 0 or not path or not Path(path).is_file():
        return None
    procs = FitProcesses(str(path), size)
    threading.Thread(target=lambda: _quietly(procs.start), daemon=True, name="sketchfit-fit-start").start()
    return procs


def _quietly(fn) -> None:
    try:
        fn()
    except SketchfitError:
        pass  # the first fit starts one itself, and says what went wrong


@dataclass(frozen=True)
class Controls:
    """The page's components (:func:`page_layout`), for the wiring functions."""

    state: gr.State
    serial: gr.State
    canvas: gr.HTML
    category: gr.Dropdown
    free: gr.Checkbox
    mirror: gr.Button
    upload: gr.UploadButton
    method: gr.Dropdown
    budget: gr.Slider
    fit: gr.Button
    cancel: gr.Button
    status: gr.Markdown
    view3d: gr.Model3D
    gallery: gr.Gallery
    downloads: tuple[gr.DownloadButton, ...]  # BVH, GLB, sketch JSON, result JSON, the character
    strokes_api: gr.Textbox
    character: gr.UploadButton


def build_app(db: PoseDatabase, presets: UIPresets | None = None, fit_procs: int = 2) -> gr.Blocks:
    """The page (see the module docstring): :func:`page_layout` wired by :func:`wire_sketch`,
    :func:`wire_fit` and :func:`wire_pose`; every control's choices and defaults come from ``presets``.

    Args:
        fit_procs: fitting processes (:mod:`sketchfit.ui.fitproc`: a fit then never slows
            another user's hints); 0, or a database without a file: fits run in threads.
    """
    from ..refine import warm_up
    from ..retrieval.session import warm_up as warm_retrieval

    warm_up()  # the first fit's gradient step would pay torch's one-time import inside its budget
    warm_retrieval(db)  # a large database's scan rows are cut now, not inside the first stroke's hints
    pre = presets or default_presets()
    store = PageStore(pre)
    procs = fit_processes(db, fit_procs)
    # Gradio's copies of the served downloads: those older than an hour removed every hour
    # (and all of them when the app starts again)
    with gr.Blocks(title="sketchfit", analytics_enabled=False, fill_width=True, delete_cache=(3600, 3600)) as demo:
        c = page_layout(db, pre, store)
        wire_sketch(c, db, store, pre)
        wire_fit(c, db, procs)
        wire_pose(c, db)
        wire_character(c, store, pre)
    demo.queue(default_concurrency_limit=4)
    return demo


def server_functions(db: PoseDatabase, store: PageStore) -> list[Callable[[dict], dict]]:
    """The page's direct calls (``gr.HTML`` server functions: no event queue), each with the
    page's id; ``canvas.js`` calls them by these names."""

    def stroke(payload):
        return L.stroke(db, store, payload)

    def drag(payload):
        return L.drag(db, store, payload)

    def lock(payload):
        return L.lock(store, payload)

    def undo_pose(payload):
        return L.undo_pose(store, payload)

    def redo_pose(payload):
        return L.redo_pose(store, payload)

    return [stroke, drag, lock, undo_pose, redo_pose]


def page_layout(db: PoseDatabase, pre: UIPresets, store: PageStore) -> Controls:
    """The page's components, inside the ``gr.Blocks`` being built (see the module docstring)."""
    html, css = page_html(pre.canvas_px)
    state = gr.State(None, delete_callback=store.forget)  # a closed session's page and downloads go too
    serial = gr.State(0)
    gr.Markdown("## sketchfit: draw a stick figure, get a 3D pose")
    with gr.Row():
        with gr.Column(scale=3, min_width=pre.canvas_px + 170):
            canvas = gr.HTML(html_template=html, css_template=css, js_on_load=canvas_js(), elem_id="sf-canvas",
                             server_functions=server_functions(db, store),
                             hint_data=H.hints(db, None, "any", presets=pre), sketch_doc="", fit_data="")
            # the readings of the pose shown (handlers.thumbnails), under the drawing they read: one
            # row of four thumbnails drawn at the size shown (the column is at least the canvas
            # wide; scale-down never enlarges one, the columns stay four however few); its title
            # above it, not floating over the first thumbnail as Gradio's label does
            gr.Markdown("**Depth alternatives**: the same drawing with limbs towards you or away (the "
                        "limbs that differ from the pose shown drawn thick). Click one to show it.",
                        elem_id="sf-alts-title")
            with gr.Row():
                gallery = gr.Gallery(label="Depth alternatives (click to pick)", show_label=False,
                                     columns=GALLERY_COLUMNS, height=H.THUMBNAIL_PX + 26, object_fit="scale-down",
                                     fit_columns=False, elem_id="sf-alts", allow_preview=False, buttons=[],
                                     interactive=False, scale=0, min_width=GALLERY_COLUMNS * (H.THUMBNAIL_PX + 8) + 18)
        with gr.Column(scale=2):
            category = gr.Dropdown(["any", *db.categories], value="any", label="Category")
            free = gr.Checkbox(False, label="Free hand (any order, parts inferred)")
            with gr.Row():
                mirror = gr.Button("Mirror left/right")
                upload = gr.UploadButton("Load sketch JSON", file_types=[".json"], type="binary")
            with gr.Row():
                method = gr.Dropdown(list(pre.methods), value=pre.method, label="Method")
                budget = gr.Slider(pre.budget_min_s, pre.budget_max_s, value=pre.budget_s, step=pre.budget_step_s,
                                   label="Budget (s)", elem_id="sf-budget")
            with gr.Row():
                fit = gr.Button("Fit pose", variant="primary", elem_id="sf-fit")
                cancel = gr.Button("Cancel", elem_id="sf-cancel")
            status = gr.Markdown("", elem_id="sf-status")
            # empty until the first fit starts (a loaded 3D view redraws all the time: CPU for nothing)
            view3d = gr.Model3D(None, label="Fitted pose (drag to orbit)", elem_id="sf-3d", height=360,
                                camera_position=VIEW_CAMERA, clear_color=(0.97, 0.97, 0.98, 1.0))
            with gr.Row():
                downloads = tuple(gr.DownloadButton(label, elem_id=f"sf-dl-{key}", interactive=False)
                                  for label, key in (("BVH", "bvh"), ("GLB", "glb"), ("Sketch JSON", "sketch"),
                                                     ("Result JSON", "result"), ("Your character", "character")))
            character = gr.UploadButton("Your character (BVH, GLB)", file_types=[".bvh", ".glb", ".gltf"],
                                        type="filepath", elem_id="sf-character")
    # an API client (gradio_client) has no page: it gives its strokes as JSON text in this hidden
    # box, {"strokes": [[[x, y], ...], ...]}, and its session's page is made here
    strokes_api = gr.Textbox(visible=False, label="strokes (JSON, for API clients)")
    return Controls(state, serial, canvas, category, free, mirror, upload, method, budget, fit, cancel, status,
                    view3d, gallery, downloads, strokes_api, character)


def _downloads(page: Page) -> tuple[gr.DownloadButton, ...]:
    """The five download buttons' updates for the page's downloads (the character's: with one)."""
    f = page.state.files
    mine = f.get("character")
    return (*(gr.DownloadButton(value=f[k], interactive=True) for k in ("bvh", "glb", "sketch", "result")),
            gr.DownloadButton(value=mine, interactive=mine is not None,
                              label=f"Your character ({Path(mine).suffix[1:].upper()})" if mine else "Your character"))


def _no_downloads() -> tuple[gr.DownloadButton, ...]:
    return tuple(gr.DownloadButton(value=None, interactive=False) for _ in range(5))


def wire_sketch(c: Controls, db: PoseDatabase, store: PageStore, pre: UIPresets) -> None:
    """The page's hello, the API clients' strokes, a new category or mode, mirroring and loading."""

    def on_hello(st, cat, fr, evt: gr.EventData):
        # the page made its id: its store entry becomes this session's page (the same object)
        data = getattr(evt, "_data", None) or {}
        try:
            page = store.bind(data.get("page"))
        except SketchfitError:
            return st
        with page.lock:
            if page.session is None and (page.state.category, page.state.free) != (cat, fr):
                page.new_canvas(cat, fr, pre)
        return page

    c.canvas.hello(on_hello, [c.state, c.category, c.free], [c.state], show_progress="hidden", queue=False)

    def on_strokes(st, cat, fr, text):
        try:
            strokes = H.parse_strokes(H.strokes_from_text(text), pre.canvas_px)
            st = store.adopt(st if st is not None else Page(pre))
            with st.lock:
                H.update_strokes(db, st, strokes, cat, fr, pre)
        except (SketchfitError, ValueError) as e:
            gr.Warning(str(e))
            return st, gr.HTML()
        return st, gr.HTML(hint_data=H.hints(db, st.state, cat, presets=pre))

    c.strokes_api.submit(on_strokes, [c.state, c.category, c.free, c.strokes_api], [c.state, c.canvas],
                         api_name="on_strokes", show_progress="hidden")

    def on_mode(st, cat, fr, n):
        # a new category or mode: a clean canvas and its torsos
        if st is not None:
            with st.lock:
                st.new_canvas(cat or "any", fr, pre)
        return st, n + 1, gr.HTML(hint_data=H.hints(db, None, cat, presets=pre),
                                  sketch_doc=f'{{"serial": {n + 1}, "strokes": []}}')

    for mode in (c.category, c.free):
        mode.change(on_mode, [c.state, c.category, c.free, c.serial], [c.state, c.serial, c.canvas],
                    show_progress="hidden")

    def on_mirror(st, n):
        try:
            return n + 1, gr.HTML(sketch_doc=H.mirror_payload(st.state if st is not None else None, n + 1))
        except SketchfitError as e:
            gr.Warning(str(e))
            return n, gr.HTML()

    c.mirror.click(on_mirror, [c.state, c.serial], [c.serial, c.canvas], show_progress="hidden")

    def on_upload(data, n):
        try:
            return n + 1, gr.HTML(sketch_doc=H.load_payload(data, n + 1, pre.canvas_px)), ""
        except SketchfitError as e:
            return n, gr.HTML(), f"**Could not load the sketch:** {e}"

    c.upload.upload(on_upload, [c.upload, c.serial], [c.serial, c.canvas, c.status])


def _fit_message(m: str, b: float, u: L.FitUpdate) -> str:
    """The status line of a fit's update ``u`` (method ``m``, budget ``b`` seconds)."""
    if not u.done:
        if u.best is None:
            return f"fitting ({m}, {b:.1f} s budget)... {u.elapsed_s:.1f} s"
        return f"fitting ({m})... {u.elapsed_s:.1f} s of {b:.1f}: score {u.best.score:.3f}"
    if u.error:
        return f"**{u.error}**"
    r = u.result
    if u.kept is not None:
        return (f"**kept the earlier fit** (score {r.score:.3f}): this one reached {u.kept:.3f} "
                f"within {b:.1f} s; a longer budget searches further")
    how = "cancelled: the best pose so far" if r.stopped else m
    return (f"**{how}**: score {r.score:.3f} (top-1 retrieval {r.start_score:.3f}), "
            f"{r.refinement_ms:.0f} ms of {b:.1f} s; drag a joint to adjust, click one to lock it")


def _fit_canvas(page: Page, n: int, u: L.FitUpdate) -> gr.HTML:
    """The canvas' update for a fit's ``n``-th update ``u``: the best pose so far, the result
    shown, or nothing new."""
    if not u.done and u.best is not None:
        doc = {"serial": f"{id(page)}-{n}", "running": True, "score": round(u.best.score, 4),
               "lines": H.part_lines(u.best.joints_canvas)}
        return gr.HTML(fit_data=json.dumps(doc))
    if u.done and not u.error:
        return gr.HTML(fit_data=json.dumps({"serial": f"{id(page)}-{n}", "running": False,
                                            **L.fit_doc(page.state)}))
    return gr.HTML()


def wire_fit(c: Controls, db: PoseDatabase, procs) -> None:
    """The Fit button's chain (the 3D view, the streamed fit, then its results) and Cancel.

    The 3D view, the alternatives and the downloads get values only, never a "no change"
    (gr.skip): Gradio builds a new component for every prop update of a session, and the file
    components built so stay alive, one Model3D and one Gallery per fit (a soak of 50 pages grew
    2.6 MiB a minute). So the fit streams its page, status and canvas alone; the view is sent
    before it (the rest pose at a page's first fit: the viewer starts up, seconds in software
    WebGL, while the fit runs) and the results after it.
    """

    def on_fit_view(st):
        if st is not None and st.state.files:
            return st.state.files["view"]
        return (st.character_view() if st is not None else None) or rest_view()

    def on_fit(st, m, b):
        if st is None or not st.state.strokes:
            yield st, "**draw at least one stroke first**", gr.HTML()
            return
        for n, u in enumerate(L.fit_stream(db, st, m, float(b), procs=procs), 1):
            yield st, _fit_message(m, float(b), u), _fit_canvas(st, n, u)

    def on_fit_shown(st):
        if st is None or not st.state.files:  # nothing fitted yet: the rest pose, no alternatives, no downloads
            return (rest_view(), [], *_no_downloads())
        return (st.state.files["view"], H.thumbnails(st.state), *_downloads(st))

    c.fit.click(on_fit_view, [c.state], [c.view3d], show_progress="hidden").then(
        on_fit, [c.state, c.method, c.budget], [c.state, c.status, c.canvas], concurrency_limit=2,
        concurrency_id="fit", show_progress="hidden").then(
        on_fit_shown, [c.state], [c.view3d, c.gallery, *c.downloads], show_progress="hidden")

    def on_cancel(st):
        L.cancel(st)  # the fit keeps its best pose so far and ends with it

    c.cancel.click(on_cancel, [c.state], None, queue=False, show_progress="hidden")


def wire_character(c: Controls, store: PageStore, pre: UIPresets) -> None:
    """"Your character": an uploaded BVH or glTF/GLB rig is posed from then on; the status says
    what was mapped, the 3D view shows it (posed, or at rest before a fit) and its download is
    the pose in its own format."""

    def on_character(st, path):
        st = store.adopt(st if st is not None else Page(pre))
        try:
            with st.lock:
                st.choose_character(path)
                view = st.state.files["view"] if st.state.result is not None else st.character_view()
        except SketchfitError as e:
            with st.lock:
                view = st.state.files.get("view") if st.state.files else (st.character_view() or rest_view())
                return (st, f"**Could not use this character:** {e}", view,
                        *(_downloads(st) if st.state.files else _no_downloads()))
        from ..rig.character import character_for

        return (st, f"**Your character:** {character_for(st.state.character).summary()}", view,
                *(_downloads(st) if st.state.files else _no_downloads()))

    c.character.upload(on_character, [c.state, c.character], [c.state, c.status, c.view3d, *c.downloads],
                       show_progress="hidden")


def wire_pose(c: Controls, db: PoseDatabase) -> None:
    """After a drag or its undo (the canvas' ``posed`` event) and a pick of a depth alternative:
    the status, the 3D view, the alternatives and the downloads follow the pose shown (a
    dragged pose's alternatives found first: :func:`~sketchfit.ui.live.find_alternatives`)."""

    def on_posed(st):
        try:
            if st is None:
                raise SketchfitError("fit a pose first")
            L.find_alternatives(db, st)
            L.refresh_downloads(st)
        except SketchfitError:
            return (gr.skip(),) * 8  # rare (a drag before any fit): the skips' components are few
        s = st.state
        return (f"moved: score {s.result.score:.3f}", s.files["view"], H.thumbnails(s), *_downloads(st))

    c.canvas.posed(on_posed, [c.state], [c.status, c.view3d, c.gallery, *c.downloads], trigger_mode="always_last",
                   show_progress="hidden", concurrency_id="posed")

    def on_pick(st, evt: gr.SelectData):
        try:
            st = H.choose_alternative(st, int(evt.index))
        except SketchfitError as e:
            return (st, f"**{e}**", gr.HTML(), None, H.thumbnails(st.state if st is not None else None),
                    *(gr.DownloadButton(),) * 5)
        s = st.state
        doc = {"serial": f"{id(st)}-pick-{len(s.undo_poses)}-{evt.index}", "running": False, **L.fit_doc(s)}
        what = "fitted pose" if s.result is s.fit else f"alternative {evt.index}"
        return (st, f"{what}: score {s.result.score:.3f}", gr.HTML(fit_data=json.dumps(doc)),
                s.files["view"], H.thumbnails(s), *_downloads(st))

    c.gallery.select(on_pick, [c.state], [c.state, c.status, c.canvas, c.view3d, c.gallery, *c.downloads])
