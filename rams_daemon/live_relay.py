"""The live view's side facing the viewers: a WebSocket relay in front of the SDK's server.

Why a relay. foxglove-sdk's server (every release on PyPI, 0.5 to 0.30) accepts only the
subprotocol ``foxglove.sdk.v1`` and answers HTTP 400 to ``foxglove.websocket.v1``, the same
protocol under its older name and the only one @foxglove/ws-protocol 0.8, Foxglove Studio 1.x
and Lichtblick up to 1.21 offer. And it leaves a daemon no say over its clients: no limit on
their number, a per-client queue of up to 1024 messages that drops the oldest message of any
channel without telling, and a ``stop()`` that waits until every client has read its close
frame (a client that stopped reading holds it until TCP gives up).

The relay answers either name, relays every message unchanged to the SDK's server on a
loopback port, and owns each viewer's socket: at most ``max_clients`` viewers (HTTP 503
beyond), a bounded :class:`Outbox` per viewer, dropped counts, and a :meth:`Relay.close`
that aborts every socket at once. The SDK still advertises, subscribes and encodes; the relay
parses only the viewer's ``subscribe``/``unsubscribe`` (to know which subscriptions carry
newest-frame-only channels) and the first bytes of each binary message.
"""

from __future__ import annotations

import asyncio
import json
import threading
from collections import deque
from collections.abc import Collection
from concurrent.futures import Future
from contextlib import suppress
from typing import Any

import structlog
from websockets.asyncio.client import ClientConnection, connect
from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.exceptions import ConnectionClosed, InvalidHandshake
from websockets.http11 import Request, Response
from websockets.typing import Subprotocol

from .errors import RamsError
from .logsetup import LogThrottle

log = structlog.get_logger(__name__)

SDK_SUBPROTOCOL = Subprotocol("foxglove.sdk.v1")
# The same protocol under its two names: foxglove-sdk's, and the one older clients offer.
SUBPROTOCOLS = (SDK_SUBPROTOCOL, Subprotocol("foxglove.websocket.v1"))
OTHER_DATA = -1  # Outbox key of a message of a channel that is not newest-frame-only
# A viewer whose socket takes nothing for this long is disconnected: it holds a live.max_clients
# slot, and neither TCP (a full receive window is probed for ever) nor a WebSocket ping (queued
# behind the data it does not read) would ever end it.
STALLED_S = 30.0
Message = str | bytes


class OutboxFull(RamsError):
    """A viewer's control messages alone (advertise, status) exceed its queue: it is disconnected."""


class ViewerStalled(RamsError):
    """A viewer's socket took nothing for STALLED_S: it is disconnected."""


class Outbox:
    """One viewer's messages not yet written to its socket, at most ``limit`` bytes.

    A message of a newest-frame-only subscription (images, their annotations: ``key`` is the
    subscription id) replaces the one of the same subscription still queued: a viewer that
    falls behind gets the newest frame, not a backlog. Over the limit, newest-frame-only
    messages are dropped first, then the oldest other data message; control messages
    (``key`` None) never are. Every drop is counted.
    """

    def __init__(self, limit: int):
        self.limit = limit
        self.size = 0
        self.dropped = 0
        self._items: deque[_Item] = deque()
        self._newest: dict[int, _Item] = {}  # subscription id -> its queued message
        self._ready = asyncio.Event()

    def put(self, message: Message, key: int | None) -> None:
        item = _Item(message, key)
        if key is not None and key != OTHER_DATA:
            old = self._newest.get(key)
            if old is not None:
                self._drop(old)
            self._newest[key] = item
        self._items.append(item)
        self.size += item.size
        while self.size > self.limit:
            self._drop(self._victim())
        self._ready.set()

    def _victim(self) -> _Item:
        if self._newest:  # the oldest newest-frame-only message
            return next(i for i in self._items if i.key is not None and self._newest.get(i.key) is i)
        for item in self._items:
            if item.message is not None and item.key is not None:
                return item
        raise OutboxFull(f"control messages exceed the {self.limit // 1024} KiB queue")

    def _drop(self, item: _Item) -> None:
        self._take(item)
        self.dropped += 1

    def _take(self, item: _Item) -> Message | None:
        message, item.message = item.message, None
        if message is not None:
            self.size -= item.size
            if item.key is not None and self._newest.get(item.key) is item:
                del self._newest[item.key]
        return message

    async def get(self) -> Message:
        while True:
            while self._items:
                message = self._take(self._items.popleft())
                if message is not None:
                    return message
            self._ready.clear()
            await self._ready.wait()


class _Item:
    __slots__ = ("message", "size", "key")

    def __init__(self, message: Message, key: int | None):
        self.message: Message | None = message
        self.size = len(message)
        self.key = key


class Relay:
    """The viewers' WebSocket server on ``host:port``, relaying to the SDK's server on loopback
    ``upstream_port``; runs an asyncio loop on the thread ``rams-live-relay``.

    ``newest_only`` are the channel ids whose messages a newer one replaces (:class:`Outbox`).
    """

    def __init__(
        self,
        host: str,
        port: int,
        upstream_port: int,
        *,
        max_clients: int,
        queue_bytes: int,
        newest_only: Collection[int],
    ):
        self.host, self.upstream = host, f"ws://127.0.0.1:{upstream_port}"
        self.max_clients, self.queue_bytes = max_clients, queue_bytes
        self.newest_only = frozenset(newest_only)
        self.requested_port = port
        self.port = 0
        self.dropped = 0  # messages dropped, all viewers (counted as they drop: it never goes back)
        self.refused = 0
        self.served = 0
        self._clients: dict[ServerConnection, tuple[ClientConnection | None, Outbox]] = {}
        self._refused_log = LogThrottle(10.0)
        self._loop = asyncio.new_event_loop()
        self._server: Server | None = None
        self._thread = threading.Thread(target=self._run, name="rams-live-relay", daemon=True)

    # ------------------------------------------------------------ lifecycle (caller's thread)
    def start(self) -> int:
        """Listen; the bound port. Raises OSError when the address cannot be bound."""
        bound: Future[int] = Future()
        self._thread.start()
        asyncio.run_coroutine_threadsafe(self._listen(bound), self._loop)
        self.port = bound.result(timeout=30)
        return self.port

    def stats(self) -> dict[str, int]:
        live = list(self._clients.values())
        return {
            "clients": len(live),
            "served": self.served,
            "refused": self.refused,
            "dropped": self.dropped,
        }

    def close(self, timeout_s: float) -> bool:
        """Stop listening and abort every viewer's and upstream socket without a close
        handshake (a viewer that reads nothing must not hold the daemon); True when the
        relay's thread ended within ``timeout_s``."""
        if self._thread.is_alive():
            asyncio.run_coroutine_threadsafe(self._shutdown(), self._loop)
            self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._loop.run_forever()
            tasks = asyncio.all_tasks(self._loop)
            for task in tasks:
                task.cancel()
            self._loop.run_until_complete(asyncio.gather(*tasks, return_exceptions=True))
        finally:
            self._loop.close()

    # ------------------------------------------------------------ the loop's thread
    async def _listen(self, bound: Future[int]) -> None:
        try:
            self._server = await serve(
                self._serve_client,
                self.host,
                self.requested_port,
                process_request=self._admit,
                select_subprotocol=self._subprotocol,
                compression=None,  # JPEG does not deflate; the CPU is the detector's
                max_size=1 << 20,
            )
        except OSError as exc:
            bound.set_exception(exc)
            self._loop.stop()
            return
        bound.set_result(self._server.sockets[0].getsockname()[1])

    async def _shutdown(self) -> None:
        if self._server is not None:
            self._server.close(close_connections=False)
        ups = []
        for conn, (up, _) in list(self._clients.items()):
            conn.transport.abort()
            if up is not None:
                ups.append(up)
        if ups:  # the SDK's server reads at once: a clean close there, in milliseconds
            await asyncio.wait([asyncio.create_task(up.close(1001)) for up in ups], timeout=0.2)
        for up in ups:
            up.transport.abort()
        self._loop.stop()

    @staticmethod
    def _offered(request: Request) -> list[str]:
        return [p.strip() for h in request.headers.get_all("Sec-WebSocket-Protocol") for p in h.split(",")]

    def _subprotocol(self, conn: ServerConnection, offered: Any) -> Subprotocol | None:
        return next((p for p in SUBPROTOCOLS if p in offered), None)

    def _admit(self, conn: ServerConnection, request: Request) -> Response | None:
        if not any(p in SUBPROTOCOLS for p in self._offered(request)):
            return conn.respond(400, f"expected the subprotocol {' or '.join(SUBPROTOCOLS)}\n")
        if len(self._clients) >= self.max_clients:
            return self._refuse(conn)
        return None

    def _refuse(self, conn: ServerConnection) -> Response:
        self.refused += 1
        held = self._refused_log.allow()
        if held is not None:
            log.warning(
                "live client refused: live.max_clients viewers are connected",
                peer=_peer(conn),
                max_clients=self.max_clients,
                refused=self.refused,
                not_logged=held,
            )
        return conn.respond(503, f"the live view serves at most {self.max_clients} clients\n")

    async def _serve_client(self, conn: ServerConnection) -> None:
        if len(self._clients) >= self.max_clients:  # two handshakes raced past _admit
            self._refuse(conn)
            await conn.close(1013, "too many clients")
            return
        outbox = Outbox(self.queue_bytes)
        self._clients[conn] = (None, outbox)
        self.served += 1
        peer, why = _peer(conn), "closed"
        try:
            async with connect(
                self.upstream,
                subprotocols=[SDK_SUBPROTOCOL],
                compression=None,
                max_size=None,
                ping_interval=None,
                open_timeout=10,
                close_timeout=1,
            ) as up:
                self._clients[conn] = (up, outbox)
                log.info("live client connected", peer=peer, subprotocol=conn.subprotocol, clients=len(self._clients))
                newest: set[int] = set()
                pumps = [
                    asyncio.create_task(self._to_sdk(conn, up, newest)),
                    asyncio.create_task(self._from_sdk(up, outbox, newest)),
                    asyncio.create_task(self._to_client(conn, outbox)),
                ]
                done, pending = await asyncio.wait(pumps, return_when=asyncio.FIRST_COMPLETED)
                for task in pending:
                    task.cancel()
                await asyncio.gather(*pending, return_exceptions=True)
                why = next((f"{type(e).__name__}: {e}" for e in (t.exception() for t in done) if e), why)
        except (OSError, InvalidHandshake, asyncio.TimeoutError) as exc:
            why = f"the live view's server cannot be reached: {exc}"
        finally:
            del self._clients[conn]
            log.info("live client left", peer=peer, reason=why[:200], dropped=outbox.dropped)

    async def _to_sdk(self, conn: ServerConnection, up: ClientConnection, newest: set[int]) -> None:
        """The viewer's messages, unchanged; its subscriptions to newest-frame-only channels noted."""
        with suppress(ConnectionClosed):  # a socket closed: the viewer left
            async for message in conn:
                if isinstance(message, str):
                    self._note_subscriptions(message, newest)
                await up.send(message)

    def _note_subscriptions(self, text: str, newest: set[int]) -> None:
        try:
            msg = json.loads(text)
            if msg.get("op") == "subscribe":
                newest.update(s["id"] for s in msg["subscriptions"] if s["channelId"] in self.newest_only)
            elif msg.get("op") == "unsubscribe":
                newest.difference_update(msg["subscriptionIds"])
        except (ValueError, KeyError, TypeError, AttributeError):
            pass  # the SDK answers a malformed request itself

    async def _from_sdk(self, up: ClientConnection, outbox: Outbox, newest: set[int]) -> None:
        with suppress(ConnectionClosed):  # a socket closed: the viewer left
            async for message in up:
                key: int | None = None
                # messageData (opcode 1): subscription id (u32 LE), log time (u64 LE), payload
                if isinstance(message, bytes) and message[:1] == b"\x01" and len(message) >= 5:
                    sub = int.from_bytes(message[1:5], "little")
                    key = sub if sub in newest else OTHER_DATA
                before = outbox.dropped
                outbox.put(message, key)
                self.dropped += outbox.dropped - before

    async def _to_client(self, conn: ServerConnection, outbox: Outbox) -> None:
        with suppress(ConnectionClosed):  # a socket closed: the viewer left
            while True:
                message = await outbox.get()
                try:  # send() waits while the socket's buffer is full
                    await asyncio.wait_for(conn.send(message), STALLED_S)
                except asyncio.TimeoutError:  # TimeoutError from Python 3.11 on
                    conn.transport.abort()  # a frame cut short: no close handshake either
                    raise ViewerStalled(f"read nothing for {STALLED_S:g} s") from None


def _peer(conn: ServerConnection) -> str:
    addr = conn.remote_address
    return f"{addr[0]}:{addr[1]}" if addr else "?"
