"""The Gradio page of the sketching interface, built by one function: :func:`build_app`.

Layout: the stroke canvas (``canvas.js`` inside a ``gr.HTML``: the page keeps the strokes,
the server sends the hint layer) with undo / redo / clear; beside it the category,
free-hand mode, mirror, loading a sketch file, the fitting method and budget, "Fit pose",
the 3D view of the result, its depth alternatives and the downloads (BVH, GLB, sketch
JSON, result JSON). Every page load has its own state. The canvas size, the methods
offered and the budget slider come from the presets (:mod:`sketchfit.ui.presets`); the
strokes' colours from the one palette (:mod:`sketchfit.render.palette`).
"""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("GRADIO_ANALYTICS_ENABLED", "False")

import gradio as gr  # noqa: E402

from ..database.table import PoseDatabase  # noqa: E402
from ..errors import SketchfitError  # noqa: E402
from ..render.palette import PART_HEX  # noqa: E402
from . import handlers as H  # noqa: E402
from .presets import UIPresets, default_presets  # noqa: E402

_HTML = """
<div class="sf-root" data-strokes="0" data-hints="0" data-size="{size}" data-palette="{palette}">
  <div class="sf-stack">
    <canvas class="sf-hints" width="{size}" height="{size}"></canvas>
    <canvas class="sf-ink" width="{size}" height="{size}"></canvas>
  </div>
  <div class="sf-bar">
    <button class="sf-undo" type="button">Undo</button>
    <button class="sf-redo" type="button">Redo</button>
    <button class="sf-clear" type="button">Clear</button>
    <select class="sf-redraw" title="the next stroke replaces this one">
      <option value="">Redraw stroke...</option>
      <option value="0">1</option><option value="1">2</option><option value="2">3</option>
      <option value="3">4</option><option value="4">5</option><option value="5">6</option>
      <option value="6">7</option>
    </select>
    <span class="sf-next"></span>
  </div>
</div>
"""

_CSS = """
.sf-stack { position: relative; width: {size}px; height: {size}px; border: 1px solid #bbb; touch-action: none; }
.sf-stack canvas { position: absolute; left: 0; top: 0; width: {size}px; height: {size}px; }
.sf-ink { cursor: crosshair; }
.sf-bar { margin-top: 6px; display: flex; gap: 8px; align-items: center; }
.sf-bar button { padding: 4px 12px; border: 1px solid #999; border-radius: 4px; background: #f4f4f4; }
.sf-next { font-weight: 600; margin-left: 10px; }
"""


def canvas_js() -> str:
    return (Path(__file__).with_name("canvas.js")).read_text(encoding="utf-8")


def page_html(size: int) -> tuple[str, str]:
    """The canvas' HTML and CSS templates for a ``size`` x ``size`` canvas, in the one palette."""
    fill = {"{size}": str(size), "{palette}": ",".join(PART_HEX)}
    html, css = _HTML, _CSS
    for k, v in fill.items():
        html, css = html.replace(k, v), css.replace(k, v)
    return html, css


def build_app(db: PoseDatabase, presets: UIPresets | None = None) -> gr.Blocks:
    """The page (see the module docstring); every control's choices and defaults come from ``presets``."""
    from ..refine import warm_up

    warm_up()  # the first fit's gradient step would pay torch's one-time import inside its budget
    pre = presets or default_presets()
    categories = ["any", *db.categories]
    html, css = page_html(pre.canvas_px)
    with gr.Blocks(title="sketchfit", analytics_enabled=False) as demo:
        state = gr.State(None, delete_callback=H.release)  # a closed session's downloads go too
        serial = gr.State(0)
        gr.Markdown("## sketchfit: draw a stick figure, get a 3D pose")
        with gr.Row():
            with gr.Column(scale=3, min_width=pre.canvas_px + 20):
                canvas = gr.HTML(html_template=html, css_template=css, js_on_load=canvas_js(), elem_id="sf-canvas",
                                 hint_data=H.hints(db, None, "any", presets=pre), sketch_doc="")
            with gr.Column(scale=2):
                category = gr.Dropdown(categories, value="any", label="Category")
                free = gr.Checkbox(False, label="Free hand (any order, parts inferred)")
                with gr.Row():
                    mirror = gr.Button("Mirror left/right")
                    upload = gr.UploadButton("Load sketch JSON", file_types=[".json"], type="binary")
                with gr.Row():
                    method = gr.Dropdown(list(pre.methods), value=pre.method, label="Method")
                    budget = gr.Slider(pre.budget_min_s, pre.budget_max_s, value=pre.budget_s, step=pre.budget_step_s,
                                       label="Budget (s)")
                fit = gr.Button("Fit pose", variant="primary", elem_id="sf-fit")
                status = gr.Markdown("", elem_id="sf-status")
                view3d = gr.Model3D(label="Fitted pose (drag to orbit)", elem_id="sf-3d", height=320)
                gallery = gr.Gallery(label="Depth alternatives (click to pick)", columns=4, height=190,
                                     elem_id="sf-alts", allow_preview=False)
                with gr.Row():
                    dl_bvh = gr.DownloadButton("BVH", elem_id="sf-dl-bvh", interactive=False)
                    dl_glb = gr.DownloadButton("GLB", elem_id="sf-dl-glb", interactive=False)
                    dl_sketch = gr.DownloadButton("Sketch JSON", elem_id="sf-dl-sketch", interactive=False)
                    dl_result = gr.DownloadButton("Result JSON", elem_id="sf-dl-result", interactive=False)

        # the page sends its strokes with the canvas's event; an API client (gradio_client) has no
        # page and gives them as JSON text in this hidden box instead: {"strokes": [[[x, y], ...], ...]}
        strokes_api = gr.Textbox(visible=False, label="strokes (JSON, for API clients)")

        def on_strokes(st, cat, fr, text, evt: gr.EventData):
            data = getattr(evt, "_data", None) or {}
            try:
                strokes = H.parse_strokes(data.get("strokes") if data or not text else H.strokes_from_text(text),
                                          pre.canvas_px)
                st = H.update_strokes(db, st, strokes, cat, fr, pre)
            except (SketchfitError, ValueError) as e:
                gr.Warning(str(e))
                return st, gr.HTML()
            return st, gr.HTML(hint_data=H.hints(db, st, cat, presets=pre))

        canvas.strokes(on_strokes, [state, category, free, strokes_api], [state, canvas], trigger_mode="always_last",
                       show_progress="hidden", queue=True)

        def on_mode(st, cat, fr, n):
            # a new category or mode: a clean canvas and its torsos
            H.release(st)
            return None, n + 1, gr.HTML(hint_data=H.hints(db, None, cat, presets=pre),
                                        sketch_doc=f'{{"serial": {n + 1}, "strokes": []}}')

        category.change(on_mode, [state, category, free, serial], [state, serial, canvas], show_progress="hidden")
        free.change(on_mode, [state, category, free, serial], [state, serial, canvas], show_progress="hidden")

        def on_mirror(st, n):
            try:
                return n + 1, gr.HTML(sketch_doc=H.mirror_payload(st, n + 1))
            except SketchfitError as e:
                gr.Warning(str(e))
                return n, gr.HTML()

        mirror.click(on_mirror, [state, serial], [serial, canvas], show_progress="hidden")

        def on_upload(data, n):
            try:
                return n + 1, gr.HTML(sketch_doc=H.load_payload(data, n + 1, pre.canvas_px)), ""
            except SketchfitError as e:
                return n, gr.HTML(), f"**Could not load the sketch:** {e}"

        upload.upload(on_upload, [upload, serial], [serial, canvas, status])

        def downloads(st):
            f = st.files
            return (gr.DownloadButton(value=f["bvh"], interactive=True), gr.DownloadButton(value=f["glb"], interactive=True),
                    gr.DownloadButton(value=f["sketch"], interactive=True),
                    gr.DownloadButton(value=f["result"], interactive=True))

        def on_fit(st, cat, m, b, progress=gr.Progress()):
            progress(0.1, desc="refining")
            try:
                st = H.fit_pose(db, st, m, float(b))
            except SketchfitError as e:
                return (st, f"**{e}**", gr.HTML(), None, [], *(gr.DownloadButton(),) * 4)
            r = st.result
            msg = (f"**{m}**: score {r.score:.3f} (top-1 retrieval {r.start_score:.3f}), "
                   f"{r.refinement_ms:.0f} ms")
            return (st, msg, gr.HTML(hint_data=H.hints(db, st, cat, fit=r.pose.joints_canvas, presets=pre)), st.files["glb"],
                    H.thumbnails(st), *downloads(st))

        fit.click(on_fit, [state, category, method, budget],
                  [state, status, canvas, view3d, gallery, dl_bvh, dl_glb, dl_sketch, dl_result])

        def on_pick(st, cat, evt: gr.SelectData):
            try:
                st = H.choose_alternative(st, int(evt.index))
            except SketchfitError as e:
                return (st, f"**{e}**", gr.HTML(), None, *(gr.DownloadButton(),) * 4)
            r = st.result
            return (st, f"alternative {evt.index}: score {r.score:.3f}",
                    gr.HTML(hint_data=H.hints(db, st, cat, fit=r.pose.joints_canvas, presets=pre)), st.files["glb"],
                    *downloads(st))

        gallery.select(on_pick, [state, category], [state, status, canvas, view3d, dl_bvh, dl_glb, dl_sketch,
                                                     dl_result])
    demo.queue(default_concurrency_limit=4)
    return demo


