"""A Foxglove WebSocket client for tests: `websockets` speaking the server's subprotocol.

It subscribes to every advertised channel and keeps (topic, receive time, payload); protobuf
payloads are decoded with google.protobuf from the FileDescriptorSet the server advertises,
JSON payloads with json: nothing of foxglove-sdk is used on this side."""

from __future__ import annotations

import asyncio
import base64
import json
import struct
import threading
import time

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01


class FoxgloveClient:
    def __init__(self, url: str):
        self.url = url
        self.channels: dict[int, dict] = {}  # channel id -> advertisement
        self.messages: list[tuple[str, float, bytes]] = []
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=lambda: asyncio.run(self._run()), daemon=True)

    def start(self) -> FoxgloveClient:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    async def _run(self) -> None:
        import websockets

        subs: dict[int, str] = {}
        try:
            for _attempt in range(50):
                try:
                    ws = await websockets.connect(self.url, subprotocols=SUBPROTOCOLS, max_size=None)
                    break
                except OSError:
                    await asyncio.sleep(0.1)
            else:
                raise ConnectionError(f"no Foxglove server at {self.url}")
            async with ws:
                while not self._stop.is_set():
                    try:
                        frame = await asyncio.wait_for(ws.recv(), 0.2)
                    except TimeoutError:
                        continue
                    if isinstance(frame, str):
                        msg = json.loads(frame)
                        if msg.get("op") == "advertise":
                            new = []
                            for ch in msg["channels"]:
                                self.channels[ch["id"]] = ch
                                sid = 1000 + ch["id"]
                                subs[sid] = ch["topic"]
                                new.append({"id": sid, "channelId": ch["id"]})
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                    elif frame[0] == MESSAGE_DATA:
                        sid, _log_ns = struct.unpack_from("<IQ", frame, 1)
                        self.messages.append((subs[sid], time.monotonic(), bytes(frame[13:])))
        except websockets.ConnectionClosedOK:
            pass  # the server stopped with the flight: a normal end
        except BaseException as exc:  # surfaced by the test
            self.error = exc

    def channel(self, topic: str) -> dict:
        return next(c for c in self.channels.values() if c["topic"] == topic)

    def decoder(self, topic: str):
        """payload bytes -> a dict (JSON) or a protobuf message (from the advertised schema)."""
        ch = self.channel(topic)
        if ch["encoding"] == "json":
            return json.loads
        from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

        fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(ch["schema"]))
        pool = descriptor_pool.DescriptorPool()
        for f in fds.file:
            pool.Add(f)
        cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(ch["schemaName"]))
        return cls.FromString
