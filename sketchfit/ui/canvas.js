// sketchfit stroke canvas: runs as gr.HTML's js_on_load (element, props, trigger, watch, server in scope).
// Two stacked canvases: the hints and the fitted pose below, the user's strokes above. The strokes live
// here (the page owns them); the server sends hints, the fitted pose, or a whole new stroke list (load /
// mirror), so a hint update can never lose or redraw a user's stroke.
// Strokes, drags and locks go to the server as direct calls (server.stroke, server.drag, ...: no event
// queue), each with this page's id; the fit streams its best pose through the fit_data prop.
(() => {
  const root = element.querySelector(".sf-root");
  const SIZE = Number(root.dataset.size) || 720;
  const COLOURS = (root.dataset.palette || "#222222").split(",");
  const PART_LABEL = ["trunk (head to pelvis)", "left shoulder", "right shoulder", "left arm", "right arm",
                      "left leg", "right leg"];
  const hintCanvas = element.querySelector("canvas.sf-hints");
  const inkCanvas = element.querySelector("canvas.sf-ink");
  const hctx = hintCanvas.getContext("2d");
  const ictx = inkCanvas.getContext("2d");
  // the page's id, its only key to its state on the server: 128 random bits from the browser's
  // cryptographic generator (getRandomValues works on plain HTTP too, where crypto's UUID helper is missing)
  const page = "p" + Array.from(crypto.getRandomValues(new Uint8Array(16)),
                                (b) => b.toString(16).padStart(2, "0")).join("");
  const state = {
    page, strokes: [], redo: [], current: null, hints: {}, fit: null, fitUpdates: 0, hintsVersion: 0,
    sent: 0, applied: 0, inflight: false, dirty: false, actions: [], redoActions: [], drag: null, errors: 0,
    fitTimes: [], dragTimes: [], timings: [], accepted: [],  // accepted: the strokes the server last took  // performance.now() of each streamed fit update; ms from pointer to pose redrawn
  };
  window.sketchfit = window.sketchfit || {};
  window.sketchfit.canvas = state;  // for tests and scripts: strokes, hints, the fitted pose

  function toCanvas(ev) {
    const r = inkCanvas.getBoundingClientRect();
    return [(ev.clientX - r.left) * SIZE / r.width, (ev.clientY - r.top) * SIZE / r.height];
  }

  function polyline(ctx, pts) {
    if (!pts || pts.length < 2) return;
    ctx.beginPath();
    ctx.moveTo(pts[0][0], pts[0][1]);
    for (let i = 1; i < pts.length; i++) ctx.lineTo(pts[i][0], pts[i][1]);
    ctx.stroke();
  }

  function drawInk() {
    ictx.clearRect(0, 0, SIZE, SIZE);
    ictx.lineCap = "round";
    ictx.lineJoin = "round";
    ictx.lineWidth = 3;
    const all = state.current ? state.strokes.concat([state.current]) : state.strokes;
    for (const s of all) {
      ictx.strokeStyle = COLOURS[s.colour % COLOURS.length];
      polyline(ictx, s.points);
    }
  }

  function drawHints() {
    const h = state.hints || {};
    hctx.clearRect(0, 0, SIZE, SIZE);
    hctx.fillStyle = "#ffffff";
    hctx.fillRect(0, 0, SIZE, SIZE);
    hctx.lineCap = "round";
    hctx.lineJoin = "round";
    // before the first stroke: a few whole faint figures where and as large as one may be drawn,
    // their trunks (the first stroke) a little stronger
    hctx.strokeStyle = "rgba(120, 140, 170, 0.28)";
    hctx.lineWidth = 3;
    for (const f of h.figures || []) for (const line of f) polyline(hctx, line);
    hctx.strokeStyle = "rgba(120, 140, 170, 0.45)";
    hctx.lineWidth = 4;
    for (const t of h.torsos || []) polyline(hctx, t);
    const poses = h.poses || [];
    for (let i = poses.length - 1; i >= 0; i--) {  // the best last, on top
      const w = Math.max(0, Math.min(1, poses[i].w));
      hctx.strokeStyle = `rgba(70, 110, 180, ${0.08 + 0.35 * w})`;
      hctx.lineWidth = 2 + 8 * w;
      for (const line of poses[i].lines) polyline(hctx, line);
    }
    const fit = state.fit;
    if (fit && fit.lines) {  // the fitted pose, over the shadows, under the strokes
      hctx.globalAlpha = 0.6;
      hctx.lineWidth = 7;
      fit.lines.forEach((line, k) => { hctx.strokeStyle = COLOURS[k % COLOURS.length]; polyline(hctx, line); });
      hctx.globalAlpha = 1.0;
      if (fit.joints && !fit.running) {  // handles to drag; a locked joint has a ring
        const locked = new Set(fit.locked || []);
        fit.joints.forEach((p, j) => {
          hctx.beginPath();
          hctx.arc(p[0], p[1], locked.has(j) ? 7 : 4.5, 0, 2 * Math.PI);
          hctx.fillStyle = locked.has(j) ? "#ffffff" : "rgba(30, 30, 30, 0.75)";
          hctx.fill();
          if (locked.has(j)) { hctx.lineWidth = 3; hctx.strokeStyle = "#111111"; hctx.stroke(); }
        });
      }
    }
    if (h.parts && h.parts.length === state.strokes.length) {  // parts the server inferred (free hand)
      h.parts.forEach((k, i) => { state.strokes[i].colour = k; });
      drawInk();
    }
    const label = element.querySelector(".sf-next");
    if (label) label.textContent = state.drag ? "dragging: release to keep" : (h.message || "");
    drawGuide();
    state.hintsVersion += 1;
    root.dataset.hints = String(state.hintsVersion);
  }

  // the small figure beside the canvas: the part to draw next highlighted, the drawn parts in their colours
  function drawGuide() {
    const h = state.hints || {};
    const drawn = new Set(h.parts || []);
    element.querySelectorAll(".sf-guide [data-part]").forEach((el) => {
      const k = Number(el.dataset.part);
      const next = h.next === k;
      el.setAttribute("stroke", drawn.has(k) || next ? COLOURS[k] : "#cccccc");
      el.setAttribute("stroke-width", next ? 7 : 4);
      el.setAttribute("stroke-dasharray", next ? "6 4" : "");
      el.classList.toggle("sf-guide-next", next);
    });
    const cap = element.querySelector(".sf-guide-caption");
    if (cap) cap.textContent = h.next >= 0 && h.next < 7 ? "next: " + PART_LABEL[h.next]
      : (drawn.size >= 7 ? "all parts drawn" : "free hand: any order");
  }

  function showError(msg) {
    state.errors += 1;
    state.lastError = msg;
    const label = element.querySelector(".sf-next");
    if (label) label.textContent = msg;
  }

  function setFit(f) {
    state.fit = f || null;
    drawHints();
  }

  // --- strokes -> hints: one call in flight, the latest stroke list always sent last
  async function send() {
    root.dataset.strokes = String(state.strokes.length);
    state.sent += 1;
    if (state.inflight) { state.dirty = true; return; }
    state.inflight = true;
    try {
      while (true) {
        state.dirty = false;
        const serial = state.sent;
        const sending = state.strokes.slice();
        const payload = { page, serial, strokes: sending.map((s) => ({ points: s.points })) };
        let r = null;
        const t0 = performance.now();
        try { r = await server.stroke(payload); } catch (e) { r = { error: String(e) }; }
        const t1 = performance.now();
        if (!state.dirty && r) {
          state.applied = serial;
          if (r.error && !r.hints) {  // refused (a stroke over the input budget): back to what the server has
            state.strokes = state.accepted.slice();
            state.redo = [];
            state.actions = state.strokes.map(() => "stroke");
            state.redoActions = [];
            root.dataset.strokes = String(state.strokes.length);
            drawInk();
            showError(r.error + " (not kept)");
          } else if (r.hints) {
            state.accepted = sending;
            state.hints = r.hints; state.fit = r.hints.fit_pose || null; drawHints();
          }
        }
        state.timings.push({ call: t1 - t0, draw: performance.now() - t1, server: r && r.ms });
        if (!state.dirty) break;
      }
    } finally { state.inflight = false; }
  }

  function strokeAction() {  // a stroke changed: the fit and its drags are gone
    state.actions = state.actions.filter((a) => a !== "pose");
    state.redoActions = [];
  }

  // --- joints: drag to move (inverse kinematics on the server), click to lock
  function nearestJoint(p) {
    const f = state.fit;
    if (!f || !f.joints || f.running) return -1;
    let best = -1, bestD = 11;
    f.joints.forEach((q, j) => { const d = Math.hypot(p[0] - q[0], p[1] - q[1]); if (d < bestD) { bestD = d; best = j; } });
    return best;
  }

  async function pump() {  // drag steps: one in flight, the latest pointer position next
    const d = state.drag;
    if (!d || d.inflight) return;
    d.inflight = true;
    try {
      while (d.pending) {
        const step = d.pending;
        d.pending = null;
        let r = null;
        try { r = await server.drag({ page, joint: d.joint, x: step[0], y: step[1], phase: step[2] }); }
        catch (e) { r = { error: String(e) }; }
        if (r && r.fit) setFit(r.fit);
        if (r && r.error) showError(r.error);
        state.dragTimes.push(performance.now() - step[3]);
        d.steps += 1;
      }
    } finally {
      d.inflight = false;
      if (d.ended && !d.pending) finishDrag(d);
    }
  }

  function finishDrag(d) {
    if (d.finished) return;
    d.finished = true;
    state.drag = null;
    if (d.moved) {
      state.actions.push("pose");
      state.redoActions = [];
      trigger("posed", { page });  // the downloads and the 3D view follow
    }
    drawHints();
  }

  inkCanvas.addEventListener("pointerdown", (ev) => {
    if (ev.button !== 0) return;
    // a busy page handles a pointerdown late, when the pointer may be up already: capturing it
    // then throws, and the stroke must not be lost for that
    try { inkCanvas.setPointerCapture(ev.pointerId); } catch (e) { /* not active any more */ }
    const p = toCanvas(ev);
    const j = nearestJoint(p);
    if (j >= 0) {
      state.drag = { joint: j, start: p, moved: false, pending: null, inflight: false, steps: 0, ended: false };
    } else {
      state.current = { part: null, colour: state.strokes.length, points: [p] };
    }
    ev.preventDefault();
  });
  inkCanvas.addEventListener("pointermove", (ev) => {
    const p = toCanvas(ev);
    const d = state.drag;
    if (d) {
      if (!d.moved && Math.hypot(p[0] - d.start[0], p[1] - d.start[1]) < 3) return;
      d.pending = [p[0], p[1], d.moved ? "move" : "start", performance.now()];
      d.moved = true;
      pump();
      return;
    }
    if (!state.current && (ev.buttons & 1)) {
      // pressed, but no pointerdown reached the canvas (pressed outside and moved in, or a press
      // the page took while it was still busy): the stroke starts here
      try { inkCanvas.setPointerCapture(ev.pointerId); } catch (e) { /* not active any more */ }
      state.current = { part: null, colour: state.strokes.length, points: [p] };
      return;
    }
    if (!state.current) return;
    const pts = state.current.points;
    // every sample the pointer gave since the last event (a busy page gets them coalesced; a pen has many)
    const samples = ev.getCoalescedEvents ? ev.getCoalescedEvents().map(toCanvas) : [];
    let added = false;
    for (const q of samples.length ? samples : [p]) {
      const last = pts[pts.length - 1];
      if (Math.hypot(q[0] - last[0], q[1] - last[1]) >= 1.0) { pts.push(q); added = true; }
    }
    if (added) drawInk();
  });
  async function finish(ev) {
    const d = state.drag;
    if (d) {
      d.ended = true;
      if (!d.moved) {  // a click on a joint: lock or unlock it
        state.drag = null;
        const r = await server.lock({ page, joint: d.joint });
        if (r && r.fit) setFit(r.fit);
        if (r && r.error) showError(r.error);
        return;
      }
      if (!d.inflight && !d.pending) finishDrag(d);
      return;
    }
    if (!state.current) return;
    const s = state.current;
    state.current = null;
    if (ev.type === "pointerup") {  // where the pointer came up: the stroke's last point
      const end = toCanvas(ev);
      const last = s.points[s.points.length - 1];
      if (Math.hypot(end[0] - last[0], end[1] - last[1]) >= 1.0) s.points.push(end);
    }
    const sel = element.querySelector(".sf-redraw");
    const target = sel && sel.value !== "" ? Number(sel.value) : null;
    if (s.points.length >= 2 && target !== null && target < state.strokes.length) {
      s.colour = state.strokes[target].colour;  // redraw one stroke in place
      state.strokes[target] = s;
      sel.value = "";
      strokeAction();
      drawInk();
      send();
    } else if (s.points.length >= 2 && state.strokes.length < 7) {
      state.strokes.push(s);
      state.redo = [];
      strokeAction();
      state.actions.push("stroke");
      drawInk();
      send();
    } else {
      drawInk();
    }
  }
  inkCanvas.addEventListener("pointerup", finish);
  inkCanvas.addEventListener("pointercancel", finish);

  async function poseStep(redo) {
    const r = await (redo ? server.redo_pose({ page }) : server.undo_pose({ page }));
    if (r && r.fit) setFit(r.fit);
    if (r && r.error) showError(r.error);
    trigger("posed", { page });
  }

  function undo() {
    const last = state.actions.length ? state.actions[state.actions.length - 1] : "stroke";
    if (last === "pose") {
      state.redoActions.push(state.actions.pop());
      poseStep(false);
      return;
    }
    if (!state.strokes.length) return;
    if (state.actions.length) state.actions.pop();
    state.redoActions = state.redoActions.filter((a) => a !== "pose");
    state.redoActions.push("stroke");
    state.redo.push(state.strokes.pop());
    drawInk();
    send();
  }
  function redo() {
    const next = state.redoActions.length ? state.redoActions[state.redoActions.length - 1] : "stroke";
    if (next === "pose") {
      state.actions.push(state.redoActions.pop());
      poseStep(true);
      return;
    }
    if (!state.redo.length) return;
    if (state.redoActions.length) state.redoActions.pop();
    state.actions.push("stroke");
    state.strokes.push(state.redo.pop());
    drawInk();
    send();
  }
  function clear() {
    if (!state.strokes.length) return;
    state.redo = state.strokes.slice().reverse();
    state.strokes = [];
    state.actions = [];
    state.redoActions = state.redo.map(() => "stroke");
    drawInk();
    send();
  }
  element.querySelector(".sf-undo").addEventListener("click", undo);
  element.querySelector(".sf-redo").addEventListener("click", redo);
  element.querySelector(".sf-clear").addEventListener("click", clear);

  // Ctrl+Z undo, Ctrl+Shift+Z (or Ctrl+Y) redo, Delete clear; not while typing in a field
  document.addEventListener("keydown", (ev) => {
    const t = ev.target;
    if (t && (t.isContentEditable || /^(INPUT|TEXTAREA|SELECT)$/.test(t.tagName))) return;
    if (!document.body.contains(root)) return;
    const mod = ev.ctrlKey || ev.metaKey;
    const key = ev.key.toLowerCase();
    if (mod && key === "z" && !ev.shiftKey) { ev.preventDefault(); undo(); }
    else if (mod && ((key === "z" && ev.shiftKey) || key === "y")) { ev.preventDefault(); redo(); }
    else if (!mod && (ev.key === "Delete" || ev.key === "Backspace")) { ev.preventDefault(); clear(); }
  });

  // The props' names are never written alone in quotes here: Gradio's gr.HTML takes any quoted name
  // in this script for a custom event, and then its prop updates hold an event listener that the
  // plain HTTP API routes (/gradio_api/call/...) cannot serialise.
  const [SKETCH_DOC, HINT_DATA, FIT_DATA] = "sketch_doc hint_data fit_data".split(" ");
  // the server replaces the stroke list (a loaded sketch, the mirror image, a new mode): serial-stamped
  watch(SKETCH_DOC, () => {
    let doc = null;
    try { doc = props.sketch_doc ? JSON.parse(props.sketch_doc) : null; } catch (e) { doc = null; }
    if (!doc || doc.serial === state.loaded) return;
    state.loaded = doc.serial;
    state.strokes = doc.strokes.map((s, i) => ({ part: s.part, colour: i, points: s.points }));
    state.redo = [];
    state.actions = state.strokes.map(() => "stroke");
    state.redoActions = [];
    state.fit = null;
    drawInk();
    send();
  });
  // hints the server sets as a prop (the page's first load, a new category or mode)
  watch(HINT_DATA, () => {
    try { state.hints = props.hint_data ? JSON.parse(props.hint_data) : {}; } catch (e) { state.hints = {}; }
    drawHints();
  });
  // the fit streams its best pose so far, then the result (fit_data: {serial, lines, joints, score, running})
  watch(FIT_DATA, () => {
    let f = null;
    try { f = props.fit_data ? JSON.parse(props.fit_data) : null; } catch (e) { f = null; }
    if (!f || f.serial === state.fitSerial) return;
    state.fitSerial = f.serial;
    state.fitUpdates += 1;
    state.fitTimes.push(performance.now());
    if (f.lines) setFit(f);
  });
  try { state.hints = props.hint_data ? JSON.parse(props.hint_data) : {}; } catch (e) { state.hints = {}; }
  trigger("hello", { page });  // ties this page's id to its Gradio session (fitting, downloads)
  drawHints();
  drawInk();
})();
