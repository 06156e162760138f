"""One MQTT v5 client (paho-mqtt) as every part of `magfuse serve` uses it: authenticated, reconnecting,
subscribing again after each connect (a restarted broker keeps no session).

    c = Client("127.0.0.1", 1883, "robot-1", password, subscriptions=[("magfuse/lab/robot-1/position", 1)],
               on_message=lambda topic, payload: ...)
    c.start(); c.publish(topic, payload); c.stop()
"""

from __future__ import annotations

import socket
import threading
from collections.abc import Callable, Sequence

import paho.mqtt.client as mqtt
from paho.mqtt.enums import CallbackAPIVersion

from magfuse.errors import UserError

QOS = 1  # at least once: a fingerprint or an answer in flight when the broker goes down is sent again


class Client:
    """A paho client on its own network thread; `connected` is set while the broker has accepted it and
    acknowledged its subscriptions (so nothing published to it after that is missed)."""

    def __init__(
        self,
        host: str,
        port: int,
        user: str | None,
        password: str | None,
        client_id: str = "",
        subscriptions: Sequence[tuple[str, int]] = (),
        on_message: Callable[[str, bytes], None] | None = None,
    ):
        self.host, self.port = host, port
        self.subscriptions = list(subscriptions)
        self.connected = threading.Event()
        self._answered = threading.Event()  # the broker accepted or refused the first connection
        self.refused: str | None = None  # the broker's reason when it refused the connection
        self.connects = 0
        self._sub_mid: int | None = None
        self._on_message = on_message
        self.mqtt = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=client_id, protocol=mqtt.MQTTv5)
        if user is not None:
            self.mqtt.username_pw_set(user, password)
        self.mqtt.reconnect_delay_set(1, 2)
        self.mqtt.max_queued_messages_set(0)
        self.mqtt.on_connect = self._connected
        self.mqtt.on_disconnect = self._disconnected
        self.mqtt.on_subscribe = self._subscribed
        self.mqtt.on_message = self._message

    def _connected(self, client, userdata, flags, reason, properties) -> None:
        if reason.is_failure:
            self.refused = str(reason)
            self._answered.set()
            return
        self.refused = None
        self.connects += 1
        sock = client.socket()
        if sock is not None:  # small messages go out at once, not after the peer's delayed ACK (~40 ms)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        if self.subscriptions:  # ready once the broker has acknowledged them (SUBACK): _subscribed
            self._sub_mid = client.subscribe(self.subscriptions)[1]
        else:
            self.connected.set()
            self._answered.set()

    def _subscribed(self, client, userdata, mid, reasons, properties) -> None:
        if mid != self._sub_mid:
            return
        bad = [str(r) for r in reasons if r.is_failure]
        if bad:
            self.refused = f"subscription refused: {', '.join(bad)}"
        else:
            self.connected.set()
        self._answered.set()

    def _disconnected(self, client, userdata, flags, reason, properties) -> None:
        self.connected.clear()

    def _message(self, client, userdata, msg) -> None:
        if self._on_message is not None:
            self._on_message(msg.topic, msg.payload)

    def start(self, timeout_s: float = 10.0) -> Client:
        """Connect and wait until the broker accepts it and its subscriptions; UserError with the broker's
        reason when it refuses either."""
        self.mqtt.connect_async(self.host, self.port, keepalive=10)
        self.mqtt.loop_start()
        self._answered.wait(timeout_s)
        if not self.connected.is_set():
            why = self.refused or "no answer"
            self.stop()
            raise UserError(f"the MQTT broker at {self.host}:{self.port} did not accept the client: {why}")
        return self

    def publish(self, topic: str, payload: bytes, qos: int = QOS) -> None:
        self.mqtt.publish(topic, payload, qos)

    def stop(self) -> None:
        self.mqtt.disconnect()
        self.mqtt.loop_stop()
