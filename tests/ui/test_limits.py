"""Every request body is bounded before anything parses it (issue 23, defect 4):
:class:`sketchfit.ui.limits.BodyLimit` as ASGI middleware, driven directly."""

from __future__ import annotations

import asyncio
import json

from sketchfit.ui.limits import MAX_REQUEST_BYTES, BodyLimit


class Downstream:
    """The app behind the middleware: reads the whole body, answers 200 with its length."""

    def __init__(self):
        self.bodies = []

    async def __call__(self, scope, receive, send):
        body = b""
        while True:
            msg = await receive()
            body += msg.get("body", b"")
            if not msg.get("more_body"):
                break
        self.bodies.append(body)
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": str(len(body)).encode()})


def _request(app, path: str, chunks: list[bytes], length: int | None = None):
    headers = [] if length is None else [(b"content-length", str(length).encode())]
    scope = {"type": "http", "method": "POST", "path": path, "headers": headers}
    pending = [{"type": "http.request", "body": c, "more_body": i < len(chunks) - 1} for i, c in enumerate(chunks)]
    sent, read = [], [0]

    async def receive():
        if pending:
            read[0] += 1
            return pending.pop(0)
        return {"type": "http.disconnect"}

    async def send(msg):
        sent.append(msg)

    asyncio.run(app(scope, receive, send))
    status = next(m["status"] for m in sent if m["type"] == "http.response.start")
    body = b"".join(m.get("body", b"") for m in sent if m["type"] == "http.response.body")
    return status, body, read[0]


def test_a_body_announced_too_long_is_refused_unread_by_the_app():
    down = Downstream()
    chunk = b"x" * 2**20
    status, body, read = _request(BodyLimit(down), "/gradio_api/component_server", [chunk] * 12, 12 * 2**20)
    assert status == 413 and "at most" in json.loads(body)["error"] and down.bodies == []
    assert read == 12  # drained (and dropped) so that the client reads the answer, not a reset


def test_a_body_without_a_length_is_cut_off_at_the_limit():
    down = Downstream()
    chunk = b"x" * 2**20
    status, body, _ = _request(BodyLimit(down), "/gradio_api/queue/join", [chunk] * 9)
    assert status == 413 and down.bodies == []


def test_bodies_within_the_limit_reach_the_app_whole():
    down = Downstream()
    parts = [b"a" * 1000, b"b" * 5000, b"c"]
    assert _request(BodyLimit(down), "/gradio_api/component_server", parts)[:2] == (200, b"6001")
    assert _request(BodyLimit(down), "/gradio_api/call/on_strokes", [b"{}"], 2)[:2] == (200, b"2")
    assert down.bodies == [b"".join(parts), b"{}"]
    at_limit = [b"z" * MAX_REQUEST_BYTES]
    assert _request(BodyLimit(down), "/x", at_limit, MAX_REQUEST_BYTES)[0] == 200


def test_the_upload_route_keeps_its_own_limit():
    down = Downstream()
    big = [b"x" * (MAX_REQUEST_BYTES + 1)]
    assert _request(BodyLimit(down), "/gradio_api/upload", big, len(big[0]))[0] == 200
