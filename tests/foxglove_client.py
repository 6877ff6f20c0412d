"""A small Foxglove WebSocket client: what the Foxglove app does to show a live source.

It connects with the protocol's subprotocol, reads ``serverInfo`` and
``advertise``, sends ``subscribe`` for every advertised channel and decodes
binary ``messageData`` frames (opcode 1: subscription id u32, log time u64,
payload; little-endian). foxglove-sdk >= 0.25 names the subprotocol
``foxglove.sdk.v1``; older servers ``foxglove.websocket.v1``: both are offered.

    python tests/foxglove_client.py ws://127.0.0.1:8765 --seconds 10   # counts per topic as JSON
                                                                       # at the end or on SIGINT
"""

from __future__ import annotations

import argparse
import asyncio
import json
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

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
    counts: dict[str, int] = field(default_factory=dict)


async def watch(
    url: str, done: Callable[[Session], bool], timeout_s: float, *, keep: bool = True, session: Session | None = None
) -> Session:
    """Subscribe to every channel and gather messages until ``done(session)`` or the timeout."""
    session = Session() if session is None else session
    subs: dict[int, str] = {}
    deadline = time.monotonic() + timeout_s
    async with connect(url, subprotocols=SUBPROTOCOLS, max_size=None, compression=None) as ws:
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
    return session


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("url")
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    session = Session()
    try:
        asyncio.run(watch(args.url, lambda s: False, args.seconds, keep=False, session=session))
    except KeyboardInterrupt:  # SIGINT ends a benchmark round: report what arrived
        pass
    print(json.dumps({"subprotocol": session.subprotocol, "counts": session.counts}), flush=True)


if __name__ == "__main__":
    main()
