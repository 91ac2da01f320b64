"""A page's state is never lost or mixed up, and every page call is bounded and answered
(issue 23): the page store's eviction and memory bound, strokes the session refuses, hostile
payloads, drags far away, the undo history's cap. Through :mod:`sketchfit.ui.live` directly."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import densify, figure

from sketchfit.ui import handlers as H
from sketchfit.ui import live as L
from sketchfit.ui.pages import Page
from sketchfit.ui.state import MAX_UNDO_STEPS

PAGE = "page-aaaaaaaa"


def _strokes(db, e: int) -> list[dict]:
    return [{"points": densify(s).tolist()} for s in figure(db, e)]


def _fitted(db, store, page=PAGE, e=25):
    assert "hints" in L.stroke(db, store, {"page": page, "serial": 1, "strokes": _strokes(db, e)})
    st = store.get(page)
    *_, last = L.fit_stream(db, st, "grad", 0.3)
    assert last.done and last.result is not None, last.error
    return st


def _shadows(reply: dict) -> list:
    return [p["lines"] for p in reply["hints"]["poses"]]


def test_a_page_that_said_hello_keeps_its_state_however_many_pages_come_after(db):
    store = L.PageStore(max_pages=4, max_warm=2)
    st = store.bind(PAGE)
    first = L.stroke(db, store, {"page": PAGE, "serial": 1, "strokes": _strokes(db, 25)[:5]})
    for k in range(70):  # other pages, more than max_pages and far more than max_warm
        L.stroke(db, store, {"page": f"other-{k:08d}", "serial": 1, "strokes": _strokes(db, 40)[:1]})
    assert len(store) <= 4 + 1 and store.warm <= 2  # the unbound ids forgotten, the rankings let go
    assert store.get(PAGE) is st and len(st.state.strokes) == 5  # the same object the page's gr.State holds
    assert st.session._ranker is None  # its ranking was let go meanwhile ...
    again = L.stroke(db, store, {"page": PAGE, "serial": 2, "strokes": _strokes(db, 25)[:5]})
    assert _shadows(again) == _shadows(first)  # ... and rebuilt from its strokes: the same hints
    more = L.stroke(db, store, {"page": PAGE, "serial": 3, "strokes": _strokes(db, 25)})
    fresh = L.stroke(db, L.PageStore(), {"page": PAGE, "serial": 3, "strokes": _strokes(db, 25)})
    assert _shadows(more) == _shadows(fresh)
    store.forget(st)
    assert store.get(PAGE) is not st  # a closed page's id starts afresh


def test_api_sessions_states_are_bounded_with_the_pages(db):
    store = L.PageStore(max_warm=3)
    states = [store.adopt(Page()) for _ in range(12)]
    for st in states:
        with st.lock:
            H.update_strokes(db, st, H.parse_strokes(_strokes(db, 30)[:3]))
        store.adopt(st)
    assert store.warm <= 3 and sum(st.session._ranker is not None for st in states) <= 3
    assert len(store) == 0  # not addressable by a page id
    assert [c.entry for c in states[0].session.top()] == [c.entry for c in states[0].state.tops[-1]]


def test_a_stroke_the_session_refuses_leaves_page_and_server_as_they_were(db):
    store = L.PageStore()
    st = _fitted(db, store)
    fit, version = st.state.result, st.state.version
    strokes = _strokes(db, 25)
    far = {"points": [[-3000.0, -3000.0], [-2900.0, -2800.0]]}  # two canvases off: the mouse in a wide window
    r = L.stroke(db, store, {"page": PAGE, "serial": 2, "strokes": [far] + strokes[1:]})
    assert "outside" in r["error"] and "hints" not in r and r["serial"] == 2
    s = st.state
    assert len(s.strokes) == 7 and s.result is fit and s.version == version  # the page reverts to these
    zero = {"points": [[300.0, 300.0], [300.0, 300.0]]}  # refused by the session itself, after it started
    r = L.stroke(db, store, {"page": PAGE, "serial": 3, "strokes": [zero] + strokes[1:]})
    assert "no length" in r["error"] and st.state is s  # the very state it had: no transition applied
    assert [c.entry for c in st.session.top()] == [c.entry for c in st.state.tops[-1]]
    assert len(L.drag(db, store, {"page": PAGE, "joint": 6, "x": 400, "y": 300, "phase": "start"})["fit"]["joints"]) == 16


@pytest.mark.parametrize("points, why", [
    (list(np.arange(40.0) + 300), "pairs"),  # a flat list
    ([[True, False], [False, True]], "pairs"),
    ([["300", "200"], ["300", "400"]], "pairs"),
    ([[300, None], [300, 400]], "pairs"),
    ([[300, 200, 1], [300, 400, 1]], "pairs"),
    ([[[300, 200]], [[300, 400]]], "pairs"),
])
def test_points_must_be_pairs_of_numbers(db, points, why):
    r = L.stroke(db, L.PageStore(), {"page": PAGE, "serial": 1, "strokes": [{"points": points}]})
    assert why in r["error"]


def test_the_point_budget_counts_points_whatever_their_nesting(db):
    # 7 strokes of 100,000 points each (700,000 against the sketch's 200,000), each one "pair" long
    flat = [{"points": [list(np.linspace(300.0, 301.0, 200_000))]} for _ in range(7)]
    r = L.stroke(db, L.PageStore(), {"page": PAGE, "serial": 1, "strokes": flat})
    assert "pairs" in r["error"] and "hints" not in r
    many = [{"points": [[300.0, 300.0 + k % 2]] * 40_000} for k in range(7)]  # 280,000 pairs
    assert "at most" in L.stroke(db, L.PageStore(), {"page": PAGE, "serial": 1, "strokes": many})["error"]


HOSTILE = [None, 5, "text", [1, 2], {}, {"page": PAGE}, {"page": PAGE, "strokes": 5},
           {"page": PAGE, "strokes": "abc"}, {"page": PAGE, "strokes": [5]}, {"page": PAGE, "strokes": [{"points": 5}]},
           {"page": PAGE, "strokes": [{"points": [[1e308, 1e308], [-1e308, 0]]}]},
           {"page": PAGE, "strokes": [[[1, 2], [3, 4]]] * 8}, {"page": ["list"]}, {"page": PAGE * 20},
           {"page": PAGE, "joint": "x", "x": 1, "y": 2}, {"page": PAGE, "joint": 1e300, "x": 1, "y": 2},
           {"page": PAGE, "joint": 3, "x": float("nan"), "y": 2}, {"page": PAGE, "joint": 3, "x": 1e308, "y": 1e308},
           {"page": PAGE, "joint": -1, "x": 1, "y": 2}, {"page": PAGE, "joint": [1], "x": {}, "y": []}]


def test_hostile_payloads_get_an_answer_never_an_exception(db):
    store = L.PageStore()
    st = _fitted(db, store)
    calls = [lambda p: L.stroke(db, store, p), lambda p: L.drag(db, store, p), lambda p: L.lock(store, p),
             lambda p: L.undo_pose(store, p), lambda p: L.redo_pose(store, p)]
    for payload in HOSTILE:
        for call in calls:
            r = call(payload)
            assert isinstance(r, dict) and ("error" in r or "hints" in r or "fit" in r), (payload, r)
    # {"page": PAGE} alone is "no strokes" (cleared): drag what is left, if anything, and draw again
    assert st.state.result is None or np.isfinite(np.asarray(st.state.result.pose.joints_canvas)).all()
    assert "hints" in L.stroke(db, store, {"page": PAGE, "serial": 9, "strokes": _strokes(db, 25)})
    assert len(st.state.strokes) == 7 and store.get(PAGE) is st


def test_a_drag_far_off_the_canvas_is_refused_and_the_next_drag_works(db):
    store = L.PageStore()
    st = _fitted(db, store)
    before = np.asarray(st.state.result.pose.joints_canvas).copy()
    r = L.drag(db, store, {"page": PAGE, "joint": 0, "x": 1e308, "y": 1e308, "phase": "start"})
    assert "outside" in r["error"] and np.array_equal(np.asarray(st.state.result.pose.joints_canvas), before)
    ok = L.drag(db, store, {"page": PAGE, "joint": 0, "x": 380.0, "y": 400.0, "phase": "start"})
    assert math.dist(ok["fit"]["joints"][0], (380.0, 400.0)) < 0.5


def test_the_undo_history_is_capped(db):
    store = L.PageStore()
    _fitted(db, store)
    for k in range(MAX_UNDO_STEPS + 30):
        r = L.drag(db, store, {"page": PAGE, "joint": 0, "x": 350.0 + k % 7, "y": 400.0, "phase": "start"})
    assert r["fit"]["undo"] == MAX_UNDO_STEPS
