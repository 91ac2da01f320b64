"""Random and hostile payloads at every page call (issue 23): strokes, drags, locks and pose
undo through :mod:`sketchfit.ui.live`, as the page's direct calls reach them, and the API
clients' strokes route. Each call is answered (hints, a pose, or an error message: never an
exception), within a fixed time, in bounded memory, and afterwards the page's strokes and the
server's are the same (the page keeps what the server accepted and goes back to it on a
refusal, as ``canvas.js`` does). In a subprocess, so that its peak memory can be measured."""

from __future__ import annotations

import pytest
from conftest import run_measured

FUZZ = r'''
import json, math, sys, time
import numpy as np, torch
torch.set_num_threads(1)
sys.path.insert(0, sys.argv[1])
from conftest import SMALL, figure, densify
from sketchfit.database import build_database
from sketchfit.refine import PSO, Polish, RefineConfig, warm_up
from sketchfit.ui import handlers as H, live as L

db = build_database(SMALL)  # its own build, not the session's: this script runs in a fresh interpreter (run_measured)
warm_up()
rng = np.random.default_rng(int(sys.argv[2]))
presets = H.default_presets().replace(refine=RefineConfig(pso=PSO(particles=6, iterations=3), polish=Polish(steps=4)))
store = L.PageStore(presets, max_pages=8, max_warm=3)
PAGES = [f"page-{k:08d}" for k in range(5)]
GOOD = [[{"points": densify(s).tolist()} for s in figure(db, e)] for e in (5, 25, 60)]
NASTY = [None, True, 0, -1, 2**63, 1e308, -1e308, float("nan"), float("inf"), "", "x" * 100_000, "NaN", [], {},
         [[]], [[1]], [None, None], {"a": 1}, [[[1, 2]]], list(range(50))]

def nasty():
    return NASTY[int(rng.integers(len(NASTY)))]

def points():
    kind = int(rng.integers(8))
    n = int(rng.integers(0, 300))
    if kind == 0:
        return nasty()
    if kind == 1:
        return rng.uniform(-3 * 720, 3 * 720, (n, 2)).tolist()  # some far off the canvas
    if kind == 2:
        p = rng.uniform(0, 720, (max(n, 2), 2)).tolist()
        p[int(rng.integers(len(p)))][int(rng.integers(2))] = nasty()
        return p
    if kind == 3:
        return [[float(v) for v in q] for q in rng.uniform(0, 720, (max(n, 2), 2)) * rng.choice([1, 1e-300, 1e300])]
    return GOOD[int(rng.integers(3))][int(rng.integers(7))]["points"]

def strokes():
    if rng.random() < 0.1:
        return nasty()
    if rng.random() < 0.4:  # a real sketch, maybe with one stroke changed
        s = [dict(x) for x in GOOD[int(rng.integers(3))][:int(rng.integers(0, 8))]]
        if s and rng.random() < 0.5:
            s[int(rng.integers(len(s)))] = {"points": points()}
        return s
    return [{"points": points()} if rng.random() < 0.8 else nasty() for _ in range(int(rng.integers(0, 9)))]

def page():
    return PAGES[int(rng.integers(len(PAGES)))] if rng.random() < 0.9 else nasty()

def payload(kind):
    if rng.random() < 0.05:
        return nasty()
    p = {"page": page(), "serial": int(rng.integers(1000))}
    if kind == "stroke":
        p["strokes"] = strokes()
    else:
        p.update(joint=int(rng.integers(-2, 18)) if rng.random() < 0.8 else nasty(),
                 x=float(rng.uniform(-2000, 3000)) if rng.random() < 0.8 else nasty(),
                 y=float(rng.uniform(-2000, 3000)) if rng.random() < 0.8 else nasty(),
                 phase=["start", "move", "end", nasty()][int(rng.integers(4))])
    return p

model = {}  # the page's strokes as canvas.js keeps them: what the server last accepted
worst, answers, mismatches = {}, {"hints": 0, "fit": 0, "error": 0}, []
calls = {"stroke": lambda p: L.stroke(db, store, p), "drag": lambda p: L.drag(db, store, p),
         "lock": lambda p: L.lock(store, p), "undo": lambda p: L.undo_pose(store, p),
         "redo": lambda p: L.redo_pose(store, p)}
for i in range(int(sys.argv[3])):
    kind = ["stroke", "stroke", "stroke", "drag", "drag", "lock", "undo", "redo"][int(rng.integers(8))]
    p = payload(kind)
    t = time.perf_counter()
    r = calls[kind](p)
    worst[kind] = max(worst.get(kind, 0.0), time.perf_counter() - t)
    assert isinstance(r, dict) and any(k in r for k in answers), (kind, r)
    answers[next(k for k in answers if k in r)] += 1
    json.dumps(r, allow_nan=False)  # what the page gets is JSON (no NaN, no objects)
    pid = p.get("page") if isinstance(p, dict) else None
    if kind == "stroke" and isinstance(pid, str) and pid in PAGES:
        if "hints" in r:
            model[pid] = [np.asarray(s["points"] if isinstance(s, dict) else s, dtype=float).reshape(-1, 2)
                          for s in p["strokes"]]
            model[pid] = [s for s in model[pid] if len(s) >= 2]
        st = store.get(pid)
        want = model.get(pid, [])
        if len(st.state.strokes) != len(want) or any(not np.array_equal(a, b) for a, b in zip(st.state.strokes, want)):
            mismatches.append(i)
    if i % 40 == 0:  # now and then a fit, so that drags have a pose to move
        st = store.get(PAGES[int(rng.integers(len(PAGES)))])
        if st.state.strokes:
            list(L.fit_stream(db, st, "pso+grad", None))
def peak_rss_mb():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
print(json.dumps({"worst_s": worst, "answers": answers, "mismatches": mismatches, "pages": len(store),
                  "warm": store.warm, "peak_rss_mb": peak_rss_mb()}))
'''


@pytest.mark.slow
def test_hostile_page_calls_are_answered_in_bounded_time_and_memory_and_page_and_server_agree(tmp_path):
    out = run_measured(tmp_path, FUZZ, "5", "400")
    assert out["mismatches"] == [], out  # page and server held the same strokes after every call
    assert all(v > 20 for v in out["answers"].values()), out  # hints, poses and refusals all came
    assert out["pages"] <= 8 and out["warm"] <= 3, out
    assert max(out["worst_s"].values()) < 2.0, out  # a stroke re-scored, a drag solved: milliseconds
    assert out["peak_rss_mb"] < 1500, out


HTTP_FUZZ = r'''
import json, socket, sys, time
import numpy as np, torch, httpx
torch.set_num_threads(1)
sys.path.insert(0, sys.argv[1])
from conftest import SMALL, figure
from sketchfit.database import build_database
from sketchfit.ui.app import launch

db = build_database(SMALL)  # its own build, not the session's: this script runs in a fresh interpreter (run_measured)
s = socket.socket(); s.bind(("127.0.0.1", 0)); port = s.getsockname()[1]; s.close()
demo = launch(db, "127.0.0.1", port, block=False)
base = f"http://127.0.0.1:{port}"
cfg = httpx.get(f"{base}/config", timeout=30).json()
canvas = next(d["targets"][0][0] for d in cfg["dependencies"] if d.get("api_name") == "on_hello")
rng = np.random.default_rng(int(sys.argv[2]))
http = httpx.Client(timeout=60)
GOOD = json.dumps({"strokes": [np.asarray(p).tolist() for p in figure(db, 30)]})
NASTY = [None, True, -1, 2**70, 1e308, "NaN", "", "x" * 50_000, [], {}, [[1, 2]], {"strokes": 5},
         '{"strokes": [[[1, 2], [NaN, 3]]]}', '{"strokes": [[[true, false], [1, 2]]]}', "[" * 10_000, GOOD]
def nasty():
    return NASTY[int(rng.integers(len(NASTY)))]
worst, statuses, bodies = {}, {}, []
for i in range(int(sys.argv[3])):
    kind = ["direct", "direct", "strokes", "fit", "raw"][int(rng.integers(5))]
    t = time.perf_counter()
    if kind == "direct":
        data = {"page": "p" + "a" * 20 if rng.random() < 0.7 else nasty(), "strokes": nasty(), "joint": nasty(),
                "x": nasty(), "y": nasty(), "phase": "start"} if rng.random() < 0.8 else nasty()
        fn = ["stroke", "drag", "lock", "undo_pose", "redo_pose", "nope"][int(rng.integers(6))]
        r = http.post(f"{base}/gradio_api/component_server",
                      json={"data": data, "component_id": canvas, "fn_name": fn, "session_hash": "fuzz1"})
        if r.status_code == 200 and fn != "nope":
            body = r.json()
            assert isinstance(body, dict) and ("error" in body or "hints" in body or "fit" in body), body
    elif kind == "strokes":
        r = http.post(f"{base}/gradio_api/call/on_strokes",
                      json={"data": ["any", False, nasty()], "session_hash": "fuzz2"})
        if r.status_code == 200:
            events = http.get(f"{base}/gradio_api/call/on_strokes/{r.json()['event_id']}").text
            assert "event: complete" in events or "event: error" in events, events[-300:]
            bodies.append(events[-200:])
    elif kind == "fit":
        r = http.post(f"{base}/gradio_api/call/on_fit",
                      json={"data": [["grad", "none", nasty()][int(rng.integers(3))], [0.3, nasty()][int(rng.integers(2))]],
                            "session_hash": "fuzz2"})
        if r.status_code == 200:
            events = http.get(f"{base}/gradio_api/call/on_fit/{r.json()['event_id']}").text
            assert "event: complete" in events or "event: error" in events, events[-300:]
    else:
        size = int(rng.choice([10, 1000, 10**6, 9 * 2**20]))
        r = http.post(f"{base}/gradio_api/component_server", content=bytes(rng.integers(0, 256, size, dtype=np.uint8)),
                      headers={"Content-Type": "application/json"})
    worst[kind] = max(worst.get(kind, 0.0), time.perf_counter() - t)
    statuses[r.status_code] = statuses.get(r.status_code, 0) + 1
demo.close()
def peak_rss_mb():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
print(json.dumps({"worst_s": worst, "statuses": statuses, "peak_rss_mb": peak_rss_mb()}))
'''


@pytest.mark.slow
def test_hostile_requests_at_the_api_routes_get_an_answer_never_a_500(tmp_path):
    out = run_measured(tmp_path, HTTP_FUZZ, "3", "100")
    assert not any(int(code) >= 500 for code in out["statuses"]), out
    assert out["statuses"].get("200", 0) > 30, out
    assert max(out["worst_s"].values()) < 10.0, out  # a 0.3 s fit through the queue, a 9 MiB body refused
    assert out["peak_rss_mb"] < 1500, out
