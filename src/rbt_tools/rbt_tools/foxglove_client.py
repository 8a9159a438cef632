"""A minimal Foxglove WebSocket client (what the Foxglove app does), for tests and benchmarks.

Speaks subprotocol ``foxglove.sdk.v1`` (the one ``foxglove-sdk`` servers accept; the same messages
as the older ``foxglove.websocket.v1``, which it can offer instead): keeps the advertised channels
and services, subscribes, collects message data with their log times and receive times, calls services, and decodes
payloads with the schema each channel advertised (``rbt_bag.reader.build_typestore``: the schema
text alone, no generated message classes). A reader thread receives; waiting is on a condition
notified at every arriving message (no sleeps). Needs the ``websockets`` package.
"""

from __future__ import annotations

import json
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

__all__ = ["SUBPROTOCOL", "FoxgloveClient", "FoxgloveClientError", "Received"]

SUBPROTOCOL = "foxglove.sdk.v1"
_OP_MESSAGE_DATA = 0x01
_OP_SERVICE_RESPONSE = 0x03
_OP_SERVICE_REQUEST = 0x02


class FoxgloveClientError(RuntimeError):
    """A condition was not met in time, or the server answered with an error."""


@dataclass(frozen=True)
class Received:
    """One message on a subscribed channel."""

    log_time_ns: int  # the server's timestamp of the message
    recv_wall_ns: int  # time.time_ns() when the client received it
    payload: bytes


@dataclass
class _State:
    server_info: dict[str, Any] | None = None
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)  # id -> advertised channel
    services: dict[str, dict[str, Any]] = field(default_factory=dict)  # name -> advertised service
    messages: dict[str, list[Received]] = field(default_factory=dict)  # topic -> received
    responses: dict[int, tuple[bool, bytes | str]] = field(default_factory=dict)  # call id -> (ok, payload/error)
    status: list[dict[str, Any]] = field(default_factory=list)
    closed: BaseException | None = None


class FoxgloveClient:
    """Connect to ``url`` (``ws://host:port``); a context manager that closes the connection."""

    def __init__(self, url: str, *, open_timeout_s: float = 10.0, subprotocol: str = SUBPROTOCOL) -> None:
        from websockets.sync.client import connect
        from websockets.typing import Subprotocol

        self.url = url
        # legacy=True: the connection object itself (this class is the context manager)
        self._ws = connect(url, subprotocols=[Subprotocol(subprotocol)], max_size=None, open_timeout=open_timeout_s,
                           legacy=True)
        self.subprotocol = self._ws.subprotocol  # what the server chose
        self._cond = threading.Condition(threading.RLock())  # re-entrant: queries work inside wait_for
        self._state = _State()
        self._subs: dict[int, str] = {}  # subscription id -> topic
        self._next_sub = 1
        self._next_call = 1
        self._decoders: dict[tuple[str, str, str], Callable[[bytes], Any]] = {}
        self._thread = threading.Thread(target=self._read, name="foxglove-client", daemon=True)
        self._thread.start()
        self.wait_for(lambda: self._state.server_info is not None, open_timeout_s, "the server's serverInfo")

    # ------------------------------------------------------------------------------ receive
    def _read(self) -> None:
        try:
            for frame in self._ws:
                if isinstance(frame, str):
                    self._on_text(json.loads(frame))
                else:
                    self._on_binary(bytes(frame))
        except Exception as exc:
            with self._cond:
                self._state.closed = exc
                self._cond.notify_all()
            return
        with self._cond:
            self._state.closed = ConnectionError("closed by the server")
            self._cond.notify_all()

    def _on_text(self, msg: dict[str, Any]) -> None:
        op = msg.get("op")
        with self._cond:
            s = self._state
            if op == "serverInfo":
                s.server_info = msg
            elif op == "advertise":
                for ch in msg["channels"]:
                    s.channels[int(ch["id"])] = ch
            elif op == "unadvertise":
                for cid in msg["channelIds"]:
                    s.channels.pop(int(cid), None)
            elif op == "advertiseServices":
                for svc in msg["services"]:
                    s.services[str(svc["name"])] = svc
            elif op == "unadvertiseServices":
                gone = {int(i) for i in msg["serviceIds"]}
                for name in [n for n, v in s.services.items() if int(v["id"]) in gone]:
                    del s.services[name]
            elif op == "serviceCallFailure":
                s.responses[int(msg["callId"])] = (False, str(msg.get("message", "")))
            elif op == "status":
                s.status.append(msg)
            self._cond.notify_all()

    def _on_binary(self, data: bytes) -> None:
        now = time.time_ns()
        op = data[0]
        with self._cond:
            if op == _OP_MESSAGE_DATA:
                sub_id, log_ns = struct.unpack_from("<IQ", data, 1)
                topic = self._subs.get(sub_id)
                if topic is not None:
                    self._state.messages.setdefault(topic, []).append(Received(log_ns, now, data[13:]))
            elif op == _OP_SERVICE_RESPONSE:
                _service_id, call_id, n = struct.unpack_from("<III", data, 1)
                self._state.responses[call_id] = (True, data[13 + n:])
            self._cond.notify_all()

    # ------------------------------------------------------------------------------- queries
    def wait_for(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Wait until ``predicate()`` holds; FoxgloveClientError on timeout.

        The predicate runs under the client's (re-entrant) lock, so it may call the query methods.
        """
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not predicate():
                if self._state.closed is not None:
                    raise FoxgloveClientError(f"connection closed while waiting for {what}: {self._state.closed}")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise FoxgloveClientError(f"timed out after {timeout_s:g} s waiting for {what}")
                self._cond.wait(left)

    @property
    def server_info(self) -> dict[str, Any] | None:
        with self._cond:
            return self._state.server_info

    def topics(self) -> dict[str, dict[str, Any]]:
        """Advertised channels by topic."""
        with self._cond:
            return {str(ch["topic"]): dict(ch) for ch in self._state.channels.values()}

    def services(self) -> dict[str, dict[str, Any]]:
        """Advertised services by name."""
        with self._cond:
            return {k: dict(v) for k, v in self._state.services.items()}

    def received(self, topic: str) -> list[Received]:
        """What arrived on ``topic`` so far (a copy)."""
        with self._cond:
            return list(self._state.messages.get(topic, ()))

    def count(self, topic: str) -> int:
        with self._cond:
            return len(self._state.messages.get(topic, ()))

    def clear(self, topic: str | None = None) -> None:
        """Forget what arrived (on ``topic``, or on every topic)."""
        with self._cond:
            if topic is None:
                self._state.messages.clear()
            else:
                self._state.messages.pop(topic, None)

    def wait_for_topics(self, topics: list[str], timeout_s: float = 20.0) -> None:
        self.wait_for(lambda: set(topics) <= {str(c["topic"]) for c in self._state.channels.values()},
                      timeout_s, f"channels {sorted(topics)}")

    def wait_for_messages(self, topic: str, count: int, timeout_s: float = 20.0) -> None:
        self.wait_for(lambda: len(self._state.messages.get(topic, ())) >= count, timeout_s,
                      f"{count} message(s) on {topic}")

    # ------------------------------------------------------------------------------- actions
    def subscribe(self, *topics: str) -> None:
        """Subscribe to the advertised channels of ``topics`` (KeyError: not advertised)."""
        chans = self.topics()
        subs = []
        with self._cond:
            for topic in topics:
                sub_id = self._next_sub
                self._next_sub += 1
                self._subs[sub_id] = topic
                subs.append({"id": sub_id, "channelId": int(chans[topic]["id"])})
        self._ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def unsubscribe(self, *topics: str) -> None:
        with self._cond:
            ids = [k for k, t in self._subs.items() if t in topics]
            for k in ids:
                del self._subs[k]
        self._ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": ids}))

    def call_service(self, name: str, payload: bytes, timeout_s: float = 15.0, encoding: str = "cdr") -> bytes:
        """Call an advertised service; its response payload (FoxgloveClientError: failed or timed out)."""
        service_id = int(self.services()[name]["id"])
        with self._cond:
            call_id = self._next_call
            self._next_call += 1
        enc = encoding.encode()
        self._ws.send(bytes([_OP_SERVICE_REQUEST]) + struct.pack("<III", service_id, call_id, len(enc)) + enc
                      + payload)
        self.wait_for(lambda: call_id in self._state.responses, timeout_s, f"the response of {name}")
        with self._cond:
            ok, body = self._state.responses.pop(call_id)
        if not ok:
            raise FoxgloveClientError(f"{name} failed: {body!s}")
        assert isinstance(body, bytes)
        return body

    # ------------------------------------------------------------------------------ decoding
    def decoder(self, topic: str) -> Callable[[bytes], Any]:
        """A function decoding ``topic``'s payloads with the schema its channel advertised."""
        ch = self.topics()[topic]
        key = (str(ch["schemaName"]), str(ch.get("schemaEncoding") or "ros2msg"), str(ch["schema"]))
        if key not in self._decoders:
            self._decoders[key] = schema_decoder(*key)
        return self._decoders[key]

    def response_decoder(self, name: str) -> Callable[[bytes], Any]:
        """A function decoding the responses of service ``name`` with its advertised response schema."""
        resp = self.services()[name]["response"]
        return schema_decoder(str(resp["schemaName"]), str(resp["schemaEncoding"]), str(resp["schema"]))

    def close(self) -> None:
        self._ws.close()
        self._thread.join(timeout=5.0)

    def __enter__(self) -> FoxgloveClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def schema_decoder(name: str, encoding: str, text: str) -> Callable[[bytes], Any]:
    """Decode CDR payloads of type ``name`` from its ``ros2msg`` schema text alone (rosbags)."""
    from rbt_bag.reader import build_typestore

    parts = name.split("/")
    msgtype = f"{parts[0]}/msg/{parts[-1]}"  # rosbags names every type pkg/msg/Name (also pkg/srv/X_Response)
    store, problem = build_typestore(msgtype, encoding, text)
    if store is None:
        raise FoxgloveClientError(f"cannot decode {name} with its advertised schema: {problem}")

    def decode(payload: bytes) -> Any:
        return store.deserialize_cdr(payload, msgtype)

    return decode
