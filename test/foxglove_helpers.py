"""A minimal Foxglove WebSocket client for the tests, and protobuf decoding from a channel's schema.

The client speaks the protocol as Foxglove does (subprotocol ``foxglove.sdk.v1``, the only one
the foxglove-sdk server accepts: a client offering only the older ``foxglove.websocket.v1`` is
refused with HTTP 400; JSON control messages; binary ``messageData`` frames: opcode 0x01,
uint32 subscription id, uint64 log time in ns, payload). Messages are decoded with
``google.protobuf`` from the advertised FileDescriptorSet, not with the SDK that encoded them.
"""

from __future__ import annotations

import asyncio
import base64
import json
import struct
import time
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

SUBPROTOCOLS = ["foxglove.sdk.v1"]
MESSAGE_DATA, TIME = 0x01, 0x02


def protobuf_class(schema_name: str, schema: bytes):
    """The message class ``schema_name`` of a serialized ``FileDescriptorSet``."""
    files = descriptor_pb2.FileDescriptorSet.FromString(schema)
    pool = descriptor_pool.DescriptorPool()
    for proto in files.file:
        pool.Add(proto)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def decode_protobuf(schema_name: str, schema: bytes, payload: bytes):
    """A protobuf payload → the message object of its schema."""
    return protobuf_class(schema_name, schema).FromString(payload)


def decode_channel_message(channel: dict[str, Any], payload: bytes):
    """Decode a payload as its advertised channel says: a protobuf message, or a dict (json)."""
    if channel["encoding"] == "protobuf":
        assert channel.get("schemaEncoding", "protobuf") == "protobuf", channel
        return decode_protobuf(channel["schemaName"], base64.b64decode(channel["schema"]), payload)
    if channel["encoding"] == "json":
        return json.loads(payload)
    raise AssertionError(f"unexpected encoding {channel['encoding']!r}")


class FoxgloveClient:
    """Connects, collects serverInfo and advertised channels, subscribes, receives messages."""

    def __init__(self, url: str):
        self.url = url
        self.server_info: dict[str, Any] | None = None
        self.channels: dict[str, dict[str, Any]] = {}  # by topic
        self.subprotocol: str | None = None
        self.times: list[int] = []
        self.session_ids: list[str] = []  # of every serverInfo (a new one: a new session)
        self._ws = None
        self._subscriptions: dict[int, dict[str, Any]] = {}

    async def connect(self, timeout: float = 20.0) -> None:
        import websockets
        deadline = time.monotonic() + timeout
        while True:
            try:
                self._ws = await websockets.connect(self.url, subprotocols=SUBPROTOCOLS,
                                                    max_size=None, open_timeout=5)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.1)
        self.subprotocol = self._ws.subprotocol

    async def close(self) -> None:
        if self._ws is not None:
            await self._ws.close()

    async def _receive(self, timeout: float):
        frame = await asyncio.wait_for(self._ws.recv(), timeout)
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg["op"] == "serverInfo":
                self.server_info = msg
                self.session_ids.append(msg.get("sessionId"))
            elif msg["op"] == "advertise":
                for channel in msg["channels"]:
                    self.channels[channel["topic"]] = channel
            elif msg["op"] == "unadvertise":
                gone = set(msg["channelIds"])
                self.channels = {t: c for t, c in self.channels.items() if c["id"] not in gone}
            return None
        if frame[0] == TIME:
            self.times.append(struct.unpack_from("<Q", frame, 1)[0])
            return None
        assert frame[0] == MESSAGE_DATA, f"unexpected binary opcode {frame[0]}"
        sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
        channel = self._subscriptions[sub_id]
        return channel["topic"], log_time, decode_channel_message(channel, bytes(frame[13:]))

    async def wait_for_channels(self, topics, timeout: float = 20.0) -> None:
        deadline = time.monotonic() + timeout
        while not set(topics) <= set(self.channels) or self.server_info is None:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"channels {sorted(topics)} not advertised; got "
                                   f"{sorted(self.channels)}")
            await self._receive(left)

    async def subscribe(self, topics) -> None:
        subscriptions = []
        for topic in topics:
            sub_id = len(self._subscriptions) + 1
            self._subscriptions[sub_id] = self.channels[topic]
            subscriptions.append({"id": sub_id, "channelId": self.channels[topic]["id"]})
        await self._ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))

    async def messages(self, count: dict[str, int], timeout: float = 30.0):
        """Receive until each topic of ``count`` has that many messages; ``{topic: [(log_time,
        message), ...]}``."""
        got: dict[str, list] = {topic: [] for topic in count}
        deadline = time.monotonic() + timeout
        while any(len(got[t]) < n for t, n in count.items()):
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"messages: wanted {count}, got "
                                   f"{ {t: len(v) for t, v in got.items()} }")
            item = await self._receive(left)
            if item is not None and item[0] in got:
                got[item[0]].append(item[1:])
        return got
