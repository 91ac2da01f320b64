// sketchfit stroke canvas: runs as gr.HTML's js_on_load (element, props, trigger, watch in scope).
// Two stacked canvases: the server's hints below, the user's strokes above. The strokes live
// here (the page owns them); the server only ever sends hints, a fitted pose, or a whole new
// stroke list (load / mirror), so a hint update can never lose or redraw a user's stroke.
(() => {
  const root = element.querySelector(".sf-root");
  // the canvas size and the part palette come from the page template (the presets, sketchfit.render.palette)
  const SIZE = Number(root.dataset.size) || 720;
  const COLOURS = (root.dataset.palette || "#222222").split(",");
  const hintCanvas = element.querySelector("canvas.sf-hints");
  const inkCanvas = element.querySelector("canvas.sf-ink");
  const hctx = hintCanvas.getContext("2d");
  const ictx = inkCanvas.getContext("2d");
  const state = { strokes: [], redo: [], current: null, hintsVersion: 0, sent: 0, fit: null };
  window.sketchfit = window.sketchfit || {};
  window.sketchfit[element.id || "canvas"] = state;  // for tests: stroke count, hint version

  function toCanvas(ev) {
    const r = inkCanvas.getBoundingClientRect();
    return [(ev.clientX - r.left) * SIZE / r.width, (ev.clientY - r.top) * SIZE / r.height];
  }

  function drawInk() {
    ictx.clearRect(0, 0, SIZE, SIZE);
    ictx.lineCap = "round";
    ictx.lineJoin = "round";
    const all = state.current ? state.strokes.concat([state.current]) : state.strokes;
    all.forEach((s, i) => {
      if (s.points.length < 2) return;
      ictx.strokeStyle = COLOURS[s.colour % COLOURS.length];
      ictx.lineWidth = 3;
      ictx.beginPath();
      ictx.moveTo(s.points[0][0], s.points[0][1]);
      for (const p of s.points.slice(1)) ictx.lineTo(p[0], p[1]);
      ictx.stroke();
    });
  }

  function polyline(ctx, pts) {
    if (!pts || pts.length < 2) return;
    ctx.beginPath();
    ctx.moveTo(pts[0][0], pts[0][1]);
    for (const p of pts.slice(1)) ctx.lineTo(p[0], p[1]);
    ctx.stroke();
  }

  function drawHints() {
    hctx.clearRect(0, 0, SIZE, SIZE);
    hctx.fillStyle = "#ffffff";
    hctx.fillRect(0, 0, SIZE, SIZE);
    let h = {};
    try { h = props.hint_data ? JSON.parse(props.hint_data) : {}; } catch (e) { h = {}; }
    hctx.lineCap = "round";
    hctx.lineJoin = "round";
    for (const t of h.torsos || []) {  // before the first stroke: where and how large to draw
      hctx.strokeStyle = "rgba(120, 140, 170, 0.35)";
      hctx.lineWidth = 4;
      polyline(hctx, t);
    }
    const poses = (h.poses || []).slice().reverse();  // the best last, on top
    for (const pose of poses) {
      const w = Math.max(0, Math.min(1, pose.w));
      hctx.strokeStyle = `rgba(70, 110, 180, ${0.08 + 0.35 * w})`;
      hctx.lineWidth = 2 + 8 * w;
      for (const line of pose.lines) polyline(hctx, line);
    }
    if (h.fit) {  // the fitted pose, over the shadows, under the strokes
      h.fit.forEach((line, k) => {
        hctx.strokeStyle = COLOURS[k % COLOURS.length];
        hctx.globalAlpha = 0.55;
        hctx.lineWidth = 7;
        polyline(hctx, line);
        hctx.globalAlpha = 1.0;
      });
    }
    if (h.parts && h.parts.length === state.strokes.length) {  // parts the server inferred (free hand)
      h.parts.forEach((k, i) => { state.strokes[i].colour = k; });
      drawInk();
    }
    const label = element.querySelector(".sf-next");
    if (label) label.textContent = h.message || "";
    state.hintsVersion += 1;
    root.dataset.hints = String(state.hintsVersion);
  }

  function send() {
    state.sent += 1;
    root.dataset.strokes = String(state.strokes.length);
    trigger("strokes", { strokes: state.strokes.map((s) => ({ part: s.part, points: s.points })),
                         serial: state.sent });
  }

  inkCanvas.addEventListener("pointerdown", (ev) => {
    if (ev.button !== 0) return;
    inkCanvas.setPointerCapture(ev.pointerId);
    state.current = { part: null, colour: state.strokes.length, points: [toCanvas(ev)] };
    ev.preventDefault();
  });
  inkCanvas.addEventListener("pointermove", (ev) => {
    if (!state.current) return;
    const p = toCanvas(ev);
    const last = state.current.points[state.current.points.length - 1];
    if (Math.hypot(p[0] - last[0], p[1] - last[1]) >= 1.0) {
      state.current.points.push(p);
      drawInk();
    }
  });
  function finish(ev) {
    if (!state.current) return;
    const s = state.current;
    state.current = null;
    const sel = element.querySelector(".sf-redraw");
    const target = sel && sel.value !== "" ? Number(sel.value) : null;
    if (s.points.length >= 2 && target !== null && target < state.strokes.length) {
      s.colour = state.strokes[target].colour;  // redraw one stroke in place
      state.strokes[target] = s;
      sel.value = "";
      drawInk();
      send();
    } else if (s.points.length >= 2 && state.strokes.length < 7) {
      state.strokes.push(s);
      state.redo = [];
      drawInk();
      send();
    } else {
      drawInk();
    }
  }
  inkCanvas.addEventListener("pointerup", finish);
  inkCanvas.addEventListener("pointercancel", finish);

  element.querySelector(".sf-undo").addEventListener("click", () => {
    if (!state.strokes.length) return;
    state.redo.push(state.strokes.pop());
    drawInk();
    send();
  });
  element.querySelector(".sf-redo").addEventListener("click", () => {
    if (!state.redo.length) return;
    state.strokes.push(state.redo.pop());
    drawInk();
    send();
  });
  element.querySelector(".sf-clear").addEventListener("click", () => {
    state.redo = state.strokes.slice().reverse();
    state.strokes = [];
    drawInk();
    send();
  });

  // the server replaces the stroke list (a loaded sketch, the mirror image): serial-stamped
  watch("sketch_doc", () => {
    let doc = null;
    try { doc = props.sketch_doc ? JSON.parse(props.sketch_doc) : null; } catch (e) { doc = null; }
    if (!doc || doc.serial === state.loaded) return;
    state.loaded = doc.serial;
    state.strokes = doc.strokes.map((s, i) => ({ part: s.part, colour: i, points: s.points }));
    state.redo = [];
    drawInk();
    send();
  });
  watch("hint_data", drawHints);
  drawHints();
  drawInk();
})();
