"""The pages' states by page id (:class:`PageStore`), and the bound on the memory they hold.

The page's direct calls (:mod:`sketchfit.ui.live`) carry no Gradio session, so every page
sends the id it made for itself; the store keeps each page's
:class:`~sketchfit.ui.handlers.UIState` under it, the same object the page's ``gr.State`` holds.
"""

from __future__ import annotations

import re
import threading
from collections import OrderedDict

from ..errors import SketchfitError
from . import handlers as H
from .presets import UIPresets, default_presets

_PAGE_ID = re.compile(r"^[A-Za-z0-9_-]{8,64}$")


class PageStore:
    """The pages' states by page id, and a bound on the memory they hold.

    * A page that said hello (:meth:`bind`: its Gradio session's ``gr.State`` holds the same
      object) is kept until that session ends (:meth:`forget`, the state's delete callback):
      never dropped while its page is open, however many other pages come and go.
    * An id seen only in direct calls (no page said hello with it) is kept among the
      ``max_pages`` most recently used such ids; older ones are forgotten.
    * Memory: only the ``max_warm`` most recently used states keep their retrieval session's
      ranking (:meth:`~sketchfit.retrieval.session.RetrievalSession.release`: about 1.5 MiB
      each on the default database); the others keep their strokes, fit and undo steps and
      rebuild the ranking from their strokes at their next call (the same hints, one
      re-scoring later). API sessions' states (:meth:`adopt`) count among them too.
    """

    def __init__(self, presets: UIPresets | None = None, max_pages: int = 64, max_warm: int = 32):
        self.presets, self.max_pages, self.max_warm = presets or default_presets(), max_pages, max_warm
        self._pages: OrderedDict[str, H.UIState] = OrderedDict()
        self._bound: set[str] = set()
        self._warm: OrderedDict[int, H.UIState] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, page_id) -> H.UIState:
        """The state of page ``page_id`` (a new one for a new id).

        Raises:
            SketchfitError: not a page id (8-64 letters, digits, ``-`` or ``_``).
        """
        if not isinstance(page_id, str) or not _PAGE_ID.match(page_id):
            raise SketchfitError("not a page id")
        with self._lock:
            st = self._pages.get(page_id)
            if st is None:
                st = self._pages[page_id] = H.UIState(presets=self.presets)
                self._evict_unbound()
            self._pages.move_to_end(page_id)
        self.touch(st)
        return st

    def bind(self, page_id) -> H.UIState:
        """The page ``page_id`` said hello from its Gradio session: its state is kept until
        :meth:`forget` (see the class docstring)."""
        st = self.get(page_id)
        with self._lock:
            if self._pages.get(page_id) is st:
                self._bound.add(page_id)
        return st

    def adopt(self, state: H.UIState) -> H.UIState:
        """A state made outside the store (an API session's): its memory is bounded with the pages'."""
        self.touch(state)
        return state

    def touch(self, state: H.UIState) -> None:
        """``state`` is in use: the most recently used; the least recently used beyond
        ``max_warm`` release their rankings (those busy now are left for later)."""
        with self._lock:
            self._warm[id(state)] = state
            self._warm.move_to_end(id(state))
            over = list(self._warm.values())[:max(0, len(self._warm) - self.max_warm)]
        for st in over:
            if st.lock.acquire(blocking=False):
                try:
                    if st.session is not None:
                        st.session.release()
                    with self._lock:
                        self._warm.pop(id(st), None)
                finally:
                    st.lock.release()

    def _evict_unbound(self) -> None:
        unbound = [k for k in self._pages if k not in self._bound]
        for k in unbound[:max(0, len(unbound) - self.max_pages)]:
            st = self._pages.pop(k)
            self._warm.pop(id(st), None)
            H.release(st)

    def forget(self, state: H.UIState | None) -> None:
        """Drop a state (its page closed) and remove its downloads."""
        with self._lock:
            for k in [k for k, v in self._pages.items() if v is state]:
                del self._pages[k]
                self._bound.discard(k)
            self._warm.pop(id(state), None)
        H.release(state)

    def __len__(self) -> int:
        return len(self._pages)

    @property
    def warm(self) -> int:
        """States holding their ranking now."""
        return len(self._warm)
