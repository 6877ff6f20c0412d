"""A small Foxglove WebSocket client: what the Foxglove app does to show a live source.

It connects with the protocol's subprotocol, reads ``serverInfo`` and
``advertise``, sends ``subscribe`` for every advertised channel and decodes
binary ``messageData`` frames (opcode 1: subscription id u32, log time u64,
payload; little-endian). foxglove-sdk names the subprotocol ``foxglove.sdk.v1``,
older servers and clients ``foxglove.websocket.v1``: both are offered unless
``subprotocols`` says otherwise.

:func:`stall` is the viewer that stopped reading: it subscribes, then never
reads again (a small receive buffer, so the server's side fills at once).

    python tests/foxglove_client.py ws://127.0.0.1:8765 --seconds 10   # counts per topic as JSON
                                                                       # at the end or on SIGINT
    python tests/foxglove_client.py ws://127.0.0.1:8765 --stall TOPIC [--stall TOPIC ...] --seconds 60
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import json
import os
import socket
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import urlsplit

from websockets.asyncio.client import connect

SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
MESSAGE_DATA = 1
_HEADER = struct.Struct("<BIQ")


@dataclass
class Session:
    subprotocol: str = ""
    server_info: dict = field(default_factory=dict)
    channels: dict[int, dict] = field(default_factory=dict)  # channel id -> advertised channel
    messages: dict[str, list[tuple[int, Any]]] = field(default_factory=dict)  # topic -> [(log_time, payload)]
    arrivals: list[tuple[str, int]] = field(default_factory=list)  # (topic, log_time) of each, in order
    counts: dict[str, int] = field(default_factory=dict)


async def watch(
    url: str,
    done: Callable[[Session], bool],
    timeout_s: float,
    *,
    keep: bool = True,
    session: Session | None = None,
    subprotocols: list[str] = SUBPROTOCOLS,
) -> Session:
    """Subscribe to every channel and gather messages until ``done(session)`` or the timeout."""
    session = Session() if session is None else session
    subs: dict[int, str] = {}
    deadline = time.monotonic() + timeout_s
    async with connect(url, subprotocols=subprotocols, max_size=None, compression=None) as ws:
        session.subprotocol = ws.subprotocol or ""
        while time.monotonic() < deadline and not done(session):
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=max(0.01, deadline - time.monotonic()))
            except asyncio.TimeoutError:
                break
            if isinstance(raw, str):
                msg = json.loads(raw)
                if msg["op"] == "serverInfo":
                    session.server_info = msg
                elif msg["op"] == "advertise":
                    new = []
                    for ch in msg["channels"]:
                        session.channels[ch["id"]] = ch
                        sub_id = len(subs) + 1
                        subs[sub_id] = ch["topic"]
                        new.append({"id": sub_id, "channelId": ch["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                continue
            opcode, sub_id, log_time = _HEADER.unpack_from(raw)
            if opcode != MESSAGE_DATA:
                continue
            topic = subs[sub_id]
            session.counts[topic] = session.counts.get(topic, 0) + 1
            if keep:
                session.messages.setdefault(topic, []).append((log_time, json.loads(raw[_HEADER.size :])))
                session.arrivals.append((topic, log_time))
    return session


def _recv_exact(sock: socket.socket, n: int) -> bytes:
    data = b""
    while len(data) < n:
        chunk = sock.recv(n - len(data))
        if not chunk:
            raise ConnectionError("the server closed the connection")
        data += chunk
    return data


def _read_frame(sock: socket.socket) -> tuple[int, bytes]:
    b0, b1 = _recv_exact(sock, 2)
    n = b1 & 0x7F
    if n == 126:
        n = struct.unpack(">H", _recv_exact(sock, 2))[0]
    elif n == 127:
        n = struct.unpack(">Q", _recv_exact(sock, 8))[0]
    return b0 & 0x0F, _recv_exact(sock, n)


def _send_text(sock: socket.socket, text: str) -> None:
    payload, mask = text.encode(), os.urandom(4)
    n = len(payload)
    head = bytes([0x81]) + (bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n))
    sock.sendall(head + mask + bytes(c ^ mask[i % 4] for i, c in enumerate(payload)))


def stall(url: str, topics: list[str], subprotocol: str = "foxglove.sdk.v1") -> socket.socket:
    """A viewer that subscribes to ``topics`` and then never reads: the open socket.

    A plain socket rather than a WebSocket library, which would go on reading into its own
    buffers; the receive buffer is set small before connecting. Raises ConnectionError when the
    server refuses the upgrade (its status line in the message).
    """
    parts = urlsplit(url)
    host, port = parts.hostname or "127.0.0.1", parts.port or 80
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.settimeout(30)
    sock.connect((host, port))
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall(
        f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
        f"Sec-WebSocket-Protocol: {subprotocol}\r\n\r\n".encode()
    )
    head = b""
    while b"\r\n\r\n" not in head:
        head += _recv_exact(sock, 1)
    status = head.split(b"\r\n")[0].decode()
    if " 101 " not in status:
        sock.close()
        raise ConnectionError(status)
    want, subs = set(topics), []
    while want:
        opcode, data = _read_frame(sock)
        msg = json.loads(data) if opcode == 1 else {}
        for ch in msg.get("channels", []) if msg.get("op") == "advertise" else []:
            if ch["topic"] in want:
                want.discard(ch["topic"])
                subs.append({"id": len(subs) + 1, "channelId": ch["id"]})
    _send_text(sock, json.dumps({"op": "subscribe", "subscriptions": subs}))
    return sock


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("url")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--stall", action="append", metavar="TOPIC", help="subscribe to TOPIC, then never read")
    args = ap.parse_args()
    if args.stall:
        held = stall(args.url, args.stall)
        print(json.dumps({"stalled": args.stall}), flush=True)
        time.sleep(args.seconds)
        held.close()
        return
    session = Session()
    try:
        asyncio.run(watch(args.url, lambda s: False, args.seconds, keep=False, session=session))
    except KeyboardInterrupt:  # SIGINT ends a benchmark round: report what arrived
        pass
    print(json.dumps({"subprotocol": session.subprotocol, "counts": session.counts}), flush=True)


if __name__ == "__main__":
    main()
