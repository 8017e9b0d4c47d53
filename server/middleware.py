"""Pure-ASGI middleware: a request body size limit (413) and security headers.

Both are plain ASGI callables, not `BaseHTTPMiddleware`, so they add microseconds,
not a task per request, to the answer path.
"""

from __future__ import annotations

import json
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data: blob:; media-src 'self' blob:; connect-src 'self'; "
    "font-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; "
    "frame-ancestors 'none'"
)
"""For the pages in web/: ES modules from /static only, no inline or eval'd script but the
pages' import maps, allowed by their hashes (`SecurityHeaders(script_hashes=...)`).
(Inline *style* attributes are allowed; they cannot run code.)"""

FRAMED_PATHS = ("/join/",)
"""The participant page, which a crowd platform may show in a frame (MTurk's
ExternalQuestion) where the operator allows it (`Settings.frame_ancestors`)."""
DOCS_PATHS = ("/docs", "/redoc")
"""FastAPI's Swagger UI / ReDoc pages load their bundle from a CDN with an inline
bootstrap script, so they get no CSP (they hold no data; every other header applies)."""


async def _reply(send: Send, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                (b"connection", b"close"),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


class BodyLimit:
    """Refuse a request body over `max_bytes` with 413, by Content-Length or by counting."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        too_big = f"request body over {self.max_bytes} bytes"
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    await _reply(send, 400, "invalid Content-Length")
                    return
                if declared > self.max_bytes:
                    await _reply(send, 413, too_big)
                    return
        if scope.get("method") in ("GET", "HEAD", "OPTIONS"):
            await self.app(scope, receive, send)
            return
        # Read the (small) body up front, counting, then replay it to the app.
        chunks: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":
                await self.app(scope, _replay([], message, receive), send)
                return
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.max_bytes:
                await _reply(send, 413, too_big)
                return
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        body = {"type": "http.request", "body": b"".join(chunks), "more_body": False}
        await self.app(scope, _replay([body], None, receive), send)


def _replay(first: list[Message], then: Message | None, receive: Receive) -> Receive:
    queue = [*first, *([then] if then is not None else [])]

    async def _receive() -> Message:
        if queue:
            return queue.pop(0)
        return await receive()

    return _receive


class SecurityHeaders:
    """nosniff, Referrer-Policy, X-Frame-Options and a CSP (not on /docs) on every response."""

    def __init__(
        self,
        app: ASGIApp,
        hsts_seconds: int = 0,
        frame_ancestors: tuple[str, ...] = (),
        script_hashes: tuple[str, ...] = (),
    ) -> None:
        self.app = app
        csp = CSP.replace("script-src 'self'", " ".join(("script-src 'self'", *script_hashes)))
        base = [
            (b"x-content-type-options", b"nosniff"),
            (b"referrer-policy", b"no-referrer"),
            (b"x-frame-options", b"DENY"),
            (b"cross-origin-opener-policy", b"same-origin"),
            (b"permissions-policy", b"camera=(), microphone=(), geolocation=()"),
        ]
        if hsts_seconds > 0:
            base.append((b"strict-transport-security", f"max-age={hsts_seconds}".encode()))
        self.base = base
        self.with_csp = [*base, (b"content-security-policy", csp.encode())]
        # Framed pages: the CSP names the allowed ancestors and X-Frame-Options goes
        # (it cannot list origins); everything else stays unframeable.
        framed_csp = csp.replace(
            "frame-ancestors 'none'", "frame-ancestors " + " ".join(frame_ancestors)
        )
        self.framed = (
            [
                *(h for h in base if h[0] != b"x-frame-options"),
                (b"content-security-policy", framed_csp.encode()),
            ]
            if frame_ancestors
            else self.with_csp
        )

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path: str = scope.get("path", "")
        extra = self.base if path.startswith(DOCS_PATHS) else self.with_csp
        if path.startswith(FRAMED_PATHS):
            extra = self.framed

        async def _send(message: Message) -> None:
            if message["type"] == "http.response.start":
                have = {k.lower() for k, _ in message.get("headers", ())}
                message["headers"] = [
                    *message.get("headers", ()),
                    *((k, v) for k, v in extra if k not in have),
                ]
            await send(message)

        await self.app(scope, receive, _send)
