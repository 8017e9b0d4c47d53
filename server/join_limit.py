"""The join rate limit as pure-ASGI middleware: a join (or decline) over the limit gets
429 with Retry-After before routing, body parsing or any store work, so a flood of
refused joins costs the server a few microseconds each (`server.services.limits`)."""

from __future__ import annotations

import json
import re

from server.middleware import ASGIApp, Receive, Scope, Send
from server.services.limits import JoinLimiter, JoinRefused

JOIN_PATH = re.compile(r"^/api/v1/studies/[^/]+/(join|decline)$")
"""What makes the server do work for an anonymous client: a join (it renders the first
queries) and a decline (it stores a row)."""


class JoinRateLimit:
    def __init__(self, app: ASGIApp, limiter: JoinLimiter) -> None:
        self.app = app
        self.limiter = limiter

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if (
            scope["type"] != "http"
            or scope.get("method") != "POST"
            or not JOIN_PATH.match(scope.get("path", ""))
        ):
            await self.app(scope, receive, send)
            return
        client = scope.get("client")
        try:
            self.limiter.admit(client[0] if client else "unknown")
        except JoinRefused as err:
            await _refuse(send, err)
            return
        await self.app(scope, receive, send)


async def _refuse(send: Send, err: JoinRefused) -> None:
    body = json.dumps({"detail": err.reason}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": err.status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                (b"retry-after", str(err.retry_after_s or 1).encode()),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})
