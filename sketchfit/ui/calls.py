"""The page's direct calls, whatever they do: how many run now (fits pause for them) and the
wrapper that makes every one of them answer."""

from __future__ import annotations

import contextlib
import functools
import logging
import threading

from ..errors import SketchfitError


class Foreground:
    """The page calls running now (strokes, drags): fits pause while there are any.

    Fits run in threads of the same process; a Python-heavy fit thread would otherwise
    share the interpreter with every other user's stroke and slow their hints several
    times over. So a fit waits, before each batch it scores, until no page call runs, at
    most ``max_wait_s`` at a time (a steady stream of strokes cannot stall a fit for good;
    its budget keeps running meanwhile).
    """

    def __init__(self, max_wait_s: float = 0.25):
        self.max_wait_s = max_wait_s
        self._n = 0
        self._cv = threading.Condition()

    @contextlib.contextmanager
    def call(self):
        with self._cv:
            self._n += 1
        try:
            yield
        finally:
            with self._cv:
                self._n -= 1
                self._cv.notify_all()

    def wait_idle(self) -> None:
        with self._cv:
            self._cv.wait_for(lambda: self._n == 0, timeout=self.max_wait_s)


#: the one of this process (the page calls of every app in it count)
FOREGROUND = Foreground()


_LOG = logging.getLogger(__name__)


def answered(fn):
    """A page call that always answers: what it refuses (a :class:`SketchfitError`) as
    ``{"error": why}`` (with the payload's ``serial``), and any other failure as ``{"error"}``
    too, logged with its traceback once: never an HTTP 500 the page cannot read."""

    @functools.wraps(fn)
    def call(*args, **kwargs):
        payload = args[-1]
        serial = payload.get("serial") if isinstance(payload, dict) else None
        try:
            return fn(*args, **kwargs)
        except SketchfitError as e:
            out = {"error": str(e)}
        except Exception as e:  # a bug: the page still gets an answer, the log the traceback
            _LOG.exception("%s failed", fn.__name__)
            out = {"error": f"the server failed ({type(e).__name__}); the request was not applied"}
        if serial is not None:
            out["serial"] = serial
        return out

    return call
