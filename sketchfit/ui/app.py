"""The Gradio sketching interface (``python app.py``): hints while you draw, then fit.

Layout: the 720 px stroke canvas (``canvas.js`` inside a ``gr.HTML``: the page keeps the
strokes, the server sends the hint layer) with undo / redo / clear; beside it the
category, free-hand mode, mirror, loading a sketch file, the fitting method and budget,
"Fit pose", the 3D view of the result, its depth alternatives and the downloads (BVH, GLB,
sketch JSON, result JSON). Every page load has its own state. The app binds to
127.0.0.1, never opens a share link and sends no analytics.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("GRADIO_ANALYTICS_ENABLED", "False")

import gradio as gr  # noqa: E402

from ..database.table import PoseDatabase  # noqa: E402
from ..errors import SketchfitError  # noqa: E402
from . import handlers as H  # noqa: E402

_HTML = """
<div class="sf-root" data-strokes="0" data-hints="0">
  <div class="sf-stack">
    <canvas class="sf-hints" width="720" height="720"></canvas>
    <canvas class="sf-ink" width="720" height="720"></canvas>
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
.sf-stack { position: relative; width: 720px; height: 720px; border: 1px solid #bbb; touch-action: none; }
.sf-stack canvas { position: absolute; left: 0; top: 0; width: 720px; height: 720px; }
.sf-ink { cursor: crosshair; }
.sf-bar { margin-top: 6px; display: flex; gap: 8px; align-items: center; }
.sf-bar button { padding: 4px 12px; border: 1px solid #999; border-radius: 4px; background: #f4f4f4; }
.sf-next { font-weight: 600; margin-left: 10px; }
"""


def canvas_js() -> str:
    return (Path(__file__).with_name("canvas.js")).read_text(encoding="utf-8")


def build_app(db: PoseDatabase) -> gr.Blocks:
    categories = ["any", *db.categories]
    with gr.Blocks(title="sketchfit", analytics_enabled=False) as demo:
        state = gr.State(None)
        serial = gr.State(0)
        gr.Markdown("## sketchfit: draw a stick figure, get a 3D pose")
        with gr.Row():
            with gr.Column(scale=3, min_width=740):
                canvas = gr.HTML(html_template=_HTML, css_template=_CSS, js_on_load=canvas_js(), elem_id="sf-canvas",
                                 hints=H.hints(db, None, "any"), load="")
            with gr.Column(scale=2):
                category = gr.Dropdown(categories, value="any", label="Category")
                free = gr.Checkbox(False, label="Free hand (any order, parts inferred)")
                with gr.Row():
                    mirror = gr.Button("Mirror left/right")
                    upload = gr.UploadButton("Load sketch JSON", file_types=[".json"], type="binary")
                with gr.Row():
                    method = gr.Dropdown(["pso+grad", "pso", "grad", "none"], value="pso+grad", label="Method")
                    budget = gr.Slider(0.2, 5.0, value=1.0, step=0.1, label="Budget (s)")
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

        def on_strokes(st, cat, fr, evt: gr.EventData):
            data = getattr(evt, "_data", None) or {}
            try:
                strokes = H.parse_strokes(data.get("strokes"))
                st = H.update_strokes(db, st, strokes, cat, fr)
            except (SketchfitError, ValueError) as e:
                gr.Warning(str(e))
                return st, gr.HTML()
            return st, gr.HTML(hints=H.hints(db, st, cat))

        canvas.strokes(on_strokes, [state, category, free], [state, canvas], trigger_mode="always_last",
                       show_progress="hidden", queue=True)

        def on_mode(cat, fr, n):
            # a new category or mode: a clean canvas and its torsos
            return None, n + 1, gr.HTML(hints=H.hints(db, None, cat),
                                        load=f'{{"serial": {n + 1}, "strokes": []}}')

        category.change(on_mode, [category, free, serial], [state, serial, canvas], show_progress="hidden")
        free.change(on_mode, [category, free, serial], [state, serial, canvas], show_progress="hidden")

        def on_mirror(st, n):
            try:
                return n + 1, gr.HTML(load=H.mirror_payload(st, n + 1))
            except SketchfitError as e:
                gr.Warning(str(e))
                return n, gr.HTML()

        mirror.click(on_mirror, [state, serial], [serial, canvas], show_progress="hidden")

        def on_upload(data, n):
            try:
                return n + 1, gr.HTML(load=H.load_payload(data, n + 1)), ""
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
            msg = (f"**{m}**: score {r['score']:.3f} (top-1 retrieval {r['start_score']:.3f}), "
                   f"{r['timing_ms']['refinement']:.0f} ms")
            return (st, msg, gr.HTML(hints=H.hints(db, st, cat, fit=r["pose"]["joints_canvas"])), st.files["glb"],
                    H.thumbnails(st), *downloads(st))

        fit.click(on_fit, [state, category, method, budget],
                  [state, status, canvas, view3d, gallery, dl_bvh, dl_glb, dl_sketch, dl_result])

        def on_pick(st, cat, evt: gr.SelectData):
            try:
                st = H.choose_alternative(st, int(evt.index))
            except SketchfitError as e:
                return (st, f"**{e}**", gr.HTML(), None, *(gr.DownloadButton(),) * 4)
            r = st.result
            return (st, f"alternative {evt.index}: score {r['score']:.3f}",
                    gr.HTML(hints=H.hints(db, st, cat, fit=r["pose"]["joints_canvas"])), st.files["glb"],
                    *downloads(st))

        gallery.select(on_pick, [state, category], [state, status, canvas, view3d, dl_bvh, dl_glb, dl_sketch,
                                                     dl_result])
    demo.queue(default_concurrency_limit=4)
    return demo


def launch(db: PoseDatabase, host: str = "127.0.0.1", port: int | None = None, block: bool = True):
    demo = build_app(db)
    demo.launch(server_name=host, server_port=port, share=False, ssr_mode=False, max_file_size="2mb",
                prevent_thread_lock=not block, show_error=True, quiet=not block)
    return demo


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="The sketchfit sketching interface.")
    ap.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    ap.add_argument("--port", type=int, default=None, help="port (default: Gradio's, 7860 or the next free one)")
    ap.add_argument("--database", default=None, help="a database file (default: the built-in one)")
    args = ap.parse_args(argv)
    from ..cli import _progress_bar
    from ..database.store import default_database, default_database_path, load_database

    if args.database:
        db = load_database(args.database)
    else:
        if not default_database_path().is_file():
            print(f"building the default database into {default_database_path()} (first run, about 10 s)")
        db = default_database(progress=_progress_bar())
    print(f"database: {db.num_entries:,} entries ({db.num_poses:,} poses)")
    launch(db, args.host, args.port)
