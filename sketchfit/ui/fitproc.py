"""Fitting in a process of its own, at a low CPU priority: :class:`FitProcess`.

A fit keeps a core busy for its whole budget, and in the server's process it shares the
Python interpreter with every user's strokes. In a process of its own (spawned: its own
interpreter, the database loaded from its file once) at a lower priority (``nice``), the
operating system runs the strokes first whenever both want a core, and no interpreter lock
is shared: one user's fit does not hold up anybody's hints. The fit is the same
:class:`~sketchfit.fitting.fitter.Fitter` run; it streams its best pose so far back and
stops when asked (a :class:`~sketchfit.refine.watch.FitWatch` on the other side). The
process dies with the server.

Messages (pickled between our own two processes only): ``("fit", sketch file JSON,
FitSettings, Hold | None, every_s)`` and ``("stop",)`` in; ``("progress", fields)``,
``("done", FitResult)``, ``("error", text)`` and ``("ready", error | None)`` out.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import signal
import sys
import threading
from collections.abc import Callable

from ..errors import SketchfitError
from ..formats.records import FitResult
from ..refine.watch import Progress

#: the nice increment of the fitting process
NICENESS = 10


def _serve(control, results, db_path: str, niceness: int) -> None:
    """The fitting process: a :func:`~sketchfit.fitting.worker.start_worker` (at ``niceness``),
    then fit what comes, one sketch at a time."""
    from ..fitting.worker import failure_reason, fit_one, start_worker
    from ..formats.jsonio import parse_json
    from ..formats.sketchfile import parse_sketch
    from ..refine import FitWatch, warm_up

    # the server ends its fitting processes with SIGTERM: exit as Python does, so that
    # multiprocessing removes this process's temporary folder (pymp-*)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    try:
        # the parent's pid watched, not the kernel's parent-death signal: that one comes when
        # the *thread* that started this process ends (a fit's thread), not the server
        db = start_worker(db_path, niceness, parent_death_signal=False)
        warm_up()
    except Exception as e:  # noqa: BLE001 - told to the server as one line
        results.send(("ready", failure_reason(e)))
        return
    results.send(("ready", None))
    while True:
        try:
            msg = control.recv()
        except (EOFError, OSError):
            return
        if msg[0] != "fit":
            continue
        _, text, settings, hold, every_s = msg
        out: dict = {}
        watch = FitWatch(on_best=lambda p: results.send(("progress", p)), every_s=every_s)

        def run() -> None:
            try:
                sketch = parse_sketch(parse_json(text, "sketch"), "sketch")
            except Exception as e:  # noqa: BLE001 - told to the server
                out["outcome"] = ("error", failure_reason(e))
                return
            o = fit_one(db, sketch, settings, "sketchfit-ui", watch=watch, hold=hold)
            out["outcome"] = ("done", o.result) if o.error is None else ("error", o.error)

        worker = threading.Thread(target=run, daemon=True)
        worker.start()
        while worker.is_alive():
            if control.poll(0.02):
                try:
                    if control.recv()[0] == "stop":
                        watch.stop()
                except (EOFError, OSError):
                    return
        results.send(out.get("outcome", ("error", "the fit failed")))


_START_LOCK = threading.Lock()


@contextlib.contextmanager
def _main_hidden():
    """A spawned process re-imports the starting script (``__main__``) unless told otherwise; the
    fitting process needs nothing from it, and a script without a ``__name__ == "__main__"``
    guard would run again there (a second server). So the script is hidden while it starts."""
    main = sys.modules.get("__main__")
    with _START_LOCK:
        saved = {k: getattr(main, k) for k in ("__file__", "__spec__") if main is not None and hasattr(main, k)}
        try:
            for k in saved:
                setattr(main, k, None) if k == "__spec__" else delattr(main, k)
            yield
        finally:
            for k, v in saved.items():
                setattr(main, k, v)


class FitProcess:
    """One fitting process for a database file (see the module docstring); one fit at a time."""

    def __init__(self, db_path: str, niceness: int = NICENESS, start_timeout_s: float = 120.0):
        ctx = mp.get_context("spawn")
        control_in, self._control = ctx.Pipe(duplex=False)  # (receiving end, sending end)
        self._results, results_out = ctx.Pipe(duplex=False)
        self.proc = ctx.Process(target=_serve, args=(control_in, results_out, db_path, niceness), daemon=True,
                                name="sketchfit-fit")
        self.busy = False
        with _main_hidden():
            self.proc.start()
        if not self._results.poll(start_timeout_s):
            self.close()
            raise SketchfitError("the fitting process did not start")
        _, err = self._results.recv()
        if err is not None:
            self.close()
            raise SketchfitError(f"the fitting process could not load the database: {err}")

    def alive(self) -> bool:
        return self.proc.is_alive()

    def fit(self, sketch_text: str, settings, hold, on_best: Callable[[Progress], None], stop: threading.Event,
            every_s: float) -> FitResult:
        """Fit one sketch (its file's JSON) there; ``on_best`` gets the best pose so far (in this
        thread); setting ``stop`` stops it (it returns the best pose so far)."""
        try:
            self._control.send(("fit", sketch_text, settings, hold, every_s))
            asked = False
            while True:
                if stop.is_set() and not asked:
                    self._control.send(("stop",))
                    asked = True
                if not self._results.poll(0.02):
                    if not self.proc.is_alive():
                        raise EOFError
                    continue
                kind, value = self._results.recv()
                if kind == "progress":
                    on_best(value)
                elif kind == "done":
                    return value
                elif kind == "error":
                    raise SketchfitError(value)
        except (EOFError, OSError):  # the pipe broke: the process is gone
            raise SketchfitError(f"the fitting process ended during the fit ({self.death()}); "
                                 "fit again (a new process starts)") from None

    def death(self) -> str:
        """How the process ended, in words (after it did)."""
        self.proc.join(timeout=2)
        code = self.proc.exitcode
        if code is None:
            return "it stopped answering"
        if code < 0:
            try:
                name = signal.Signals(-code).name
            except ValueError:
                name = f"signal {-code}"
            why = ": out of memory, or by hand" if -code == signal.SIGKILL else ""
            return f"killed by {name}{why}"
        return f"exit code {code}"

    def close(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(timeout=5)


class FitProcesses:
    """Up to ``size`` fitting processes for one database file, started when first needed (or
    by :meth:`start`) and replaced when one died; a fit takes a free one or waits for one."""

    def __init__(self, db_path: str, size: int = 2, niceness: int = NICENESS):
        self.db_path, self.size, self.niceness = db_path, size, niceness
        self._procs: list[FitProcess] = []
        self._cv = threading.Condition()

    def _take(self) -> FitProcess:
        with self._cv:
            while True:
                self._procs = [p for p in self._procs if p.alive() or p.busy]
                for p in self._procs:
                    if not p.busy:
                        p.busy = True
                        return p
                if len(self._procs) < self.size:
                    break
                self._cv.wait()
        p = FitProcess(self.db_path, self.niceness)  # (seconds: outside the lock)
        with self._cv:
            p.busy = True
            self._procs.append(p)
        return p

    def fit(self, *args, **kwargs) -> FitResult:
        p = self._take()
        try:
            return p.fit(*args, **kwargs)
        finally:
            with self._cv:
                p.busy = False
                if not p.alive():
                    self._procs.remove(p)
                self._cv.notify()

    def start(self) -> None:
        """Start one process now (the first fit would otherwise wait for its start)."""
        with self._cv:
            if self._procs:
                return
        p = FitProcess(self.db_path, self.niceness)
        with self._cv:
            self._procs.append(p)
            self._cv.notify()

    def close(self) -> None:
        with self._cv:
            for p in self._procs:
                p.close()
            self._procs = []
