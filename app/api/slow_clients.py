"""Bounds on slow clients: a connection must send its request head within ``header_timeout_s``
(uvicorn's own keep-alive timer restarts at every byte, so a client trickling one byte at a time held a
connection forever), and a request body must keep arriving (``body_timeout_s`` between chunks) and be
complete within ``body_deadline_s``; otherwise 408 (body) or the connection is closed (head)."""

from __future__ import annotations

import asyncio
import time

import h11
from starlette.exceptions import HTTPException as StarletteHTTPException
from uvicorn.protocols.http.h11_impl import H11Protocol

from app.api.problems import problem


def head_deadline_protocol(header_timeout_s: float) -> type[H11Protocol]:
    """uvicorn's h11 protocol with a deadline on each request head (from the connection or the end of
    the previous response until the head is parsed)."""

    class HeadDeadlineProtocol(H11Protocol):
        _head_timer: asyncio.TimerHandle | None = None

        def _arm(self) -> None:
            self._disarm()
            self._head_timer = self.loop.call_later(header_timeout_s, self._too_slow)

        def _disarm(self) -> None:
            if self._head_timer is not None:
                self._head_timer.cancel()
                self._head_timer = None

        def _too_slow(self) -> None:
            if self.conn.their_state is h11.IDLE and not self.transport.is_closing():
                self.transport.close()

        def connection_made(self, transport):  # type: ignore[override]
            super().connection_made(transport)
            self._arm()

        def data_received(self, data: bytes) -> None:
            super().data_received(data)
            if self.conn.their_state is not h11.IDLE:  # the head has been parsed
                self._disarm()

        def on_response_complete(self) -> None:
            super().on_response_complete()
            if not self.transport.is_closing() and self.conn.their_state is h11.IDLE:
                self._arm()

        def connection_lost(self, exc: Exception | None) -> None:
            self._disarm()
            super().connection_lost(exc)

    return HeadDeadlineProtocol


class BodyTimeout:
    """ASGI middleware: 408 when a request body stalls for ``body_timeout_s`` or is not complete within
    ``body_deadline_s`` of the request's start (nothing is stored: the handler sees an error)."""

    def __init__(self, app, body_timeout_s: float, body_deadline_s: float):
        self.app = app
        self.body_timeout_s = body_timeout_s
        self.body_deadline_s = body_deadline_s

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        deadline = time.monotonic() + self.body_deadline_s
        started = False
        body_done = False

        async def timed_receive():
            nonlocal body_done
            if body_done:  # e.g. a streaming response waiting for the disconnect: no deadline
                return await receive()
            left = deadline - time.monotonic()
            try:
                async with asyncio.timeout(max(0.0, min(self.body_timeout_s, left))):
                    message = await receive()
            except TimeoutError:
                raise _BodyTooSlow(self.body_timeout_s, self.body_deadline_s) from None
            body_done = message["type"] != "http.request" or not message.get("more_body", False)
            return message

        async def tracking_send(message):
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, timed_receive, tracking_send)
        except _BodyTooSlow as exc:  # raised outside a route (the app's handler renders it inside)
            if not started:
                response = problem(408, exc.detail, instance=scope.get("path"), headers=exc.headers)
                await response(scope, receive, send)


class _BodyTooSlow(StarletteHTTPException):
    """An HTTPException, so that FastAPI's handler answers it (problem+json 408) like any 4xx."""

    def __init__(self, pause_s: float, total_s: float):
        super().__init__(
            408,
            f"the request body did not arrive in time (a pause over {pause_s:g} s, or more than "
            f"{total_s:g} s in all); send it faster or in a smaller file",
            headers={"Connection": "close"},
        )
