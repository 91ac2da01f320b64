"""Soak the app: many pages drawing, fitting and dragging against one server for minutes,
through the same HTTP calls the page makes (issue 23). Not a test: it prints numbers.

Each simulated page makes its own page id and Gradio session, says hello (the page's
``hello`` event: its id becomes its session's state), then loops: the seven strokes of a
figure one at a time (the page's direct ``stroke`` call with the whole list), a fit through
the queue (``on_fit``, the app's fitting processes), a few joint drags (direct ``drag``
calls), a clear. Every page draws its figure at a place of its own, so a state that got
mixed up shows (the strokes' count in the hints, the fitted pelvis near its own strokes),
and a lost one too ("fit a pose first" after a fit). Every ten seconds the server's memory
(this process, the app in a thread, plus its fitting processes) is sampled.

    python scripts/soak_app.py [--pages 50] [--minutes 10] [--budget 0.5] [--database FILE] [--trace]

Printed: the memory curve (MiB against minutes), requests by kind with their median and
p95 latency, HTTP errors (any status but 200), state mismatches and losses; with ``--trace``,
the source lines whose Python allocations grew most after the first minute (tracemalloc:
what the server's resident memory gains beyond them is native memory, torch's or the C
allocator's).
"""

from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import json
import os
import socket
import statistics
import sys
import threading
import time
import uuid
from collections import defaultdict
from pathlib import Path

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def rss_mib(pid: int) -> float:
    try:
        for line in open(f"/proc/{pid}/status"):
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def children(pid: int) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = open(f"/proc/{d}/stat").read()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d))
    return out


class Page:
    """One simulated page: its id, its Gradio session, its figure."""

    def __init__(self, base: str, ids: dict, strokes: list[np.ndarray], stats, lock):
        self.base, self.ids, self.strokes, self.stats, self.lock = base, ids, strokes, stats, lock
        self.page, self.session = "p" + uuid.uuid4().hex, uuid.uuid4().hex[:11]
        self.http = httpx.Client(timeout=120)

    def _note(self, kind: str, seconds: float, status: int, problem: str | None = None) -> None:
        with self.lock:
            self.stats["t"][kind].append(seconds)
            if status != 200:
                self.stats["http"].append((kind, status))
            if problem:
                self.stats["problems"].append(f"{kind}: {problem}")

    def direct(self, fn: str, data: dict) -> dict:
        t = time.perf_counter()
        r = self.http.post(f"{self.base}/gradio_api/component_server",
                           json={"data": data, "component_id": self.ids["canvas"], "fn_name": fn,
                                 "session_hash": self.session})
        self._note(fn, time.perf_counter() - t, r.status_code)
        return r.json() if r.status_code == 200 else {}

    def hello(self) -> None:
        t = time.perf_counter()
        r = self.http.post(f"{self.base}/gradio_api/run/predict",
                           json={"data": [None, "any", False], "event_data": {"page": self.page},
                                 "fn_index": self.ids["hello"], "trigger_id": self.ids["canvas"],
                                 "session_hash": self.session})
        self._note("hello", time.perf_counter() - t, r.status_code)

    def queued(self, fn: str, data: list, trigger: int | None = None) -> tuple[int, list | None, str]:
        """One queued event as the page runs it: join, then read its stream to the end: ``(HTTP
        status, the output data or None, the error)``."""
        r = self.http.post(f"{self.base}/gradio_api/queue/join",
                           json={"data": data, "fn_index": self.ids[fn], "trigger_id": trigger,
                                 "session_hash": self.session, "event_data": None})
        if r.status_code != 200:
            return r.status_code, None, ""
        with self.http.stream("GET", f"{self.base}/gradio_api/queue/data", params={"session_hash": self.session}) as s:
            for line in s.iter_lines():
                if line.startswith("data:") and (msg := json.loads(line[5:])).get("msg") == "process_completed":
                    out = msg.get("output") or {}
                    return 200, (out.get("data") if msg.get("success") else None), str(out.get("error"))
        return 200, None, "the stream ended"

    def fit(self, budget: float) -> str:
        """The Fit button's chain: the 3D view first, the fit's stream, then its results."""
        t = time.perf_counter()
        status, _, err = self.queued("fit_view", [None], self.ids["fit_button"])
        last = ""
        if status == 200:
            status, data, err = self.queued("fit", [None, "grad", budget])
            last = str(data[1]) if data else f"error: {err}"
        if status == 200:
            status, data, err = self.queued("fit_shown", [None])
            if data is None:
                last = f"error after the fit: {err}"
        self._note("fit", time.perf_counter() - t, status)
        return last

    def cycle(self, budget: float, rng: np.random.Generator) -> None:
        sent = []
        for k, pts in enumerate(self.strokes):
            sent.append({"points": (pts + rng.normal(0, 0.5, pts.shape)).round(2).tolist()})
            r = self.direct("stroke", {"page": self.page, "serial": k + 1, "strokes": sent})
            if "hints" not in r:
                self._note("stroke", 0.0, 200, f"no hints: {r.get('error')}")
            elif len(r["hints"]["parts"]) != k + 1:
                self._note("stroke", 0.0, 200, f"{len(r['hints']['parts'])} strokes on the server, {k + 1} sent")
        status = self.fit(budget)
        if "score" not in status:
            self._note("fit", 0.0, 200, f"status {status[:120]!r}")
            return
        pelvis = self.strokes[0][-1]
        for _ in range(3):
            r = self.direct("drag", {"page": self.page, "joint": 6, "x": float(pelvis[0] + 80), "y": float(pelvis[1]),
                                     "phase": "start"})
            if "fit" not in r:
                self._note("drag", 0.0, 200, f"{r.get('error')}")  # "fit a pose first": the state was lost
                return
            fitted = np.asarray(r["fit"]["joints"][0])
            if np.linalg.norm(fitted - pelvis) > 60:  # another page's pose
                self._note("drag", 0.0, 200, f"the pelvis at {fitted.round()} far from this page's {pelvis.round()}")
        self.direct("stroke", {"page": self.page, "serial": 99, "strokes": []})  # clear


class MallInfo2(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                               "fsmblks", "uordblks", "fordblks", "keepcost")]


def c_heap_mib() -> tuple[float, float, float] | None:
    """glibc's own count (``mallinfo2``, all arenas): MiB in use, MiB free but kept, MiB mapped
    for large blocks; None where the C library has no ``mallinfo2``."""
    try:
        f = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").mallinfo2
    except (OSError, AttributeError):
        return None
    f.restype = MallInfo2
    m = f()
    return m.uordblks / 2**20, m.fordblks / 2**20, m.hblkhd / 2**20


def tensor_census() -> tuple[float, int, dict]:
    """The live torch tensors' storages in this process: MiB (each storage once), tensors,
    and MiB by (dtype, shape) (tracemalloc does not see torch's allocations), with the count of
    objects the garbage collector tracks by ``("objects", type)``."""
    import gc

    import torch

    seen, total, count, by = set(), 0, 0, defaultdict(float)
    for o in gc.get_objects():
        t = type(o)
        by[("objects", f"{t.__dict__.get('__module__', '?') if isinstance(t.__dict__.get('__module__'), str) else '?'}"
                       f".{t.__qualname__}")] += 1
        try:
            if not isinstance(o, torch.Tensor):
                continue
            st = o.untyped_storage()
            count += 1
            key = (st.data_ptr(), st.nbytes())
            if key in seen or st.nbytes() == 0:
                continue
            seen.add(key)
            total += st.nbytes()
            by[(str(o.dtype), tuple(o.shape))] += st.nbytes() / 2**20
        except Exception:  # noqa: BLE001 - a tensor freed or odd while we look
            continue
    return total / 2**20, count, by


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pages", type=int, default=50)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--budget", type=float, default=0.5)
    ap.add_argument("--database", default=None)
    ap.add_argument("--trace", action="store_true", help="trace Python allocations (tracemalloc, slower): the "
                    "lines whose memory grew most between the end of the first minute and the end")
    ap.add_argument("--census", action="store_true", help="every minute, glibc's heap in use and free, and the live "
                    "torch tensors' memory (which tracemalloc does not see); at the end, the tensor shapes that grew most")
    args = ap.parse_args()
    if args.trace:
        import tracemalloc

        tracemalloc.start(1)
    from conftest import densify, figure

    from sketchfit.database import default_database, load_database
    from sketchfit.threads import use_measured_threads
    from sketchfit.ui.app import launch

    use_measured_threads()
    db = load_database(args.database) if args.database else default_database()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    demo = launch(db, "127.0.0.1", port, block=False)
    base = f"http://127.0.0.1:{port}"
    cfg = httpx.get(f"{base}/config", timeout=30).json()
    deps = {d.get("api_name"): d for d in cfg["dependencies"]}
    ids = {"hello": deps["on_hello"]["id"], "fit": deps["on_fit"]["id"], "fit_view": deps["on_fit_view"]["id"],
           "fit_shown": deps["on_fit_shown"]["id"], "canvas": deps["on_hello"]["targets"][0][0],
           "fit_button": deps["on_fit_view"]["targets"][0][0]}
    stats, lock = {"t": defaultdict(list), "http": [], "problems": []}, threading.Lock()
    stop = time.time() + 60 * args.minutes
    entries = np.linspace(-(db.num_entries // 4), db.num_entries // 4 - 1, args.pages).astype(int)  # from the middle

    def run(i: int) -> None:
        rng = np.random.default_rng(i)
        shift = np.array([(i % 7 - 3) * 30.0, (i // 7 % 5 - 2) * 25.0])  # a place of its own on the canvas
        page = Page(base, ids, [densify(p) + shift for p in figure(db, int(entries[i]))], stats, lock)
        page.hello()
        while time.time() < stop:
            try:
                page.cycle(args.budget, rng)
            except (httpx.HTTPError, ValueError, KeyError) as e:
                with lock:
                    stats["problems"].append(f"{type(e).__name__}: {e}")
                time.sleep(1.0)

    me = os.getpid()
    curve = []
    t0 = time.time()
    threads = [threading.Thread(target=run, args=(i,), daemon=True) for i in range(args.pages)]
    for th in threads:
        th.start()
        time.sleep(0.05)
    first, census_first, census_at = None, None, 0.0
    while any(th.is_alive() for th in threads):
        if args.trace and first is None and time.time() - t0 > 60:
            first = tracemalloc.take_snapshot()
        if args.census and time.time() - census_at >= 60:
            census_at = time.time()
            mib, n, by = tensor_census()
            heap = c_heap_mib()
            census_first = census_first if census_first is not None or time.time() - t0 < 60 else by
            print(f"[{(time.time() - t0) / 60:5.1f} min] census: torch tensors {mib:7.1f} MiB in {n} tensors; C heap "
                  + ("-" if heap is None else f"in use {heap[0]:.0f} MiB, free kept {heap[1]:.0f} MiB, mapped {heap[2]:.0f} MiB"),
                  flush=True)
        kids = children(me)
        curve.append((time.time() - t0, rss_mib(me), sum(rss_mib(k) for k in kids)))
        print(f"[{curve[-1][0] / 60:5.1f} min] server {curve[-1][1]:7.0f} MiB, fitting processes {curve[-1][2]:6.0f} MiB, "
              f"requests {sum(len(v) for v in stats['t'].values())}, HTTP errors {len(stats['http'])}, "
              f"problems {len(stats['problems'])}", flush=True)
        time.sleep(10)
    if first is not None:
        print("\nPython allocations that grew most since the first minute:")
        for stat in tracemalloc.take_snapshot().compare_to(first, "lineno")[:15]:
            print(f"  {stat.size_diff / 2**20:+8.2f} MiB in {stat.count_diff:+7d} blocks  {stat.traceback[0]}")
    if census_first is not None:
        _, _, by = tensor_census()
        grown = sorted(((by.get(k, 0.0) - census_first.get(k, 0.0), k) for k in set(by) | set(census_first)), reverse=True)
        print("\ntorch tensors whose memory grew most since the first minute (MiB, dtype, shape):")
        for d, k in [g for g in grown if g[1][0] != "objects"][:10]:
            print(f"  {d:+8.2f}  {k[0]} {k[1]}")
        print("\nobjects (tracked by the garbage collector) whose count grew most since the first minute:")
        for d, k in [g for g in grown if g[1][0] == "objects"][:12]:
            print(f"  {d:+8.0f}  {k[1]}")
    demo.close()
    print("\nmemory (minutes, server MiB, fitting processes MiB):")
    for t, a, b in curve[:: max(1, len(curve) // 30)]:
        print(f"  {t / 60:5.1f}  {a:7.0f}  {b:6.0f}")
    print(f"peak server {max(a for _, a, _ in curve):.0f} MiB; first third {max(a for t, a, _ in curve if t < 20 * args.minutes):.0f}, "
          f"last third {max(a for t, a, _ in curve if t >= 40 * args.minutes):.0f}")
    print("\nrequests: kind, count, median ms, p95 ms")
    for kind, v in sorted(stats["t"].items()):
        v = [x for x in v if x > 0]
        if v:
            print(f"  {kind:7s} {len(v):6d} {1e3 * statistics.median(v):8.1f} {1e3 * sorted(v)[int(0.95 * len(v))]:8.1f}")
    print(f"HTTP errors: {len(stats['http'])} {stats['http'][:10]}")
    print(f"state problems: {len(stats['problems'])} {stats['problems'][:10]}")


if __name__ == "__main__":
    main()
