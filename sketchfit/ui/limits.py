"""Bounded requests: the app refuses a request body over :data:`MAX_REQUEST_BYTES` before
anything parses it (Gradio's file upload route has its own limit, ``max_file_size``).

The largest legitimate body is a sketch at the input budget: 200,000 points
(:data:`~sketchfit.formats.sketch.MAX_POINTS_PER_SKETCH`) as JSON pairs at full float
precision, about 38 bytes each, 7.6 MB; the page's direct calls, the API routes and the queue
all carry no more. A body announced larger (``Content-Length``) is answered 413 without being
parsed or kept; one sent without a length is read up to the limit and answered 413 when it goes
past it. Before answering, the rest of the body is read and dropped (up to :data:`DRAIN_BYTES`,
in constant memory), so that the client reads the answer instead of a reset connection.
"""

from __future__ import annotations

import json

from ..formats.sketch import MAX_POINTS_PER_SKETCH

#: the largest request body the app reads (bytes): the sketch budget's worth of JSON
MAX_REQUEST_BYTES = 8 * 2**20
#: how much of a refused body is read (and dropped) before the answer; a longer one is cut off
DRAIN_BYTES = 256 * 2**20
#: paths with limits of their own (Gradio's uploads: ``max_file_size``)
OWN_LIMIT = ("/gradio_api/upload",)


class BodyLimit:
    """ASGI middleware: HTTP request bodies at most ``limit`` bytes (see the module docstring)."""

    def __init__(self, app, limit: int = MAX_REQUEST_BYTES):
        self.app, self.limit = app, limit

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope.get("path", "").rstrip("/").endswith(OWN_LIMIT):
            return await self.app(scope, receive, send)
        length = dict(scope.get("headers") or ()).get(b"content-length")
        if length is not None:
            try:
                n = int(length)
            except ValueError:
                return await _refuse(send, 400, "a Content-Length that is not a number")
            if n > self.limit:
                await _drain(receive, 0)
                return await _refuse(send, 413, self._why(n))
            return await self.app(scope, receive, send)
        chunks, n = [], 0  # no length given: read it here, up to the limit, then hand it on
        while True:
            msg = await receive()
            if msg["type"] != "http.request":
                return
            chunks.append(msg.get("body", b""))
            n += len(chunks[-1])
            more = msg.get("more_body", False)
            if n > self.limit:
                chunks.clear()
                if more:
                    await _drain(receive, n)
                return await _refuse(send, 413, self._why(n, more=more))
            if not more:
                break
        body, sent = b"".join(chunks), False

        async def replay():
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        return await self.app(scope, replay, send)

    def _why(self, n: int, more: bool = False) -> str:
        return (f"the request body is {'over ' if more else ''}{n:,} bytes; at most {self.limit:,} are read "
                f"(a sketch of {MAX_POINTS_PER_SKETCH:,} points as JSON)")


async def _drain(receive, n: int) -> None:
    """Read the rest of a request body and drop it, up to :data:`DRAIN_BYTES` in all."""
    while n <= DRAIN_BYTES:
        msg = await receive()
        if msg["type"] != "http.request":
            return
        n += len(msg.get("body", b""))
        if not msg.get("more_body", False):
            return


async def _refuse(send, status: int, why: str) -> None:
    body = json.dumps({"error": why}).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                            (b"connection", b"close")]})
    await send({"type": "http.response.body", "body": body})
