"""The serial gateway: a mobile node on a USB port, its fingerprints published as if it spoke MQTT itself.

    magfuse serve gateway --port /dev/ttyUSB0 --broker 127.0.0.1:1883 --site lab --node robot-1
        --password-file robot-1.pw --rate 2

It says HELLO to the node (magfuse.link.BoardLink), then asks it for one FINGERPRINT at a time (SAMPLE) at
the rate given and publishes each on the node's topic (magfuse.serve.node.NodeClient), the frame as the
node wrote it, re-encoded by the same codec. The node's positions come back on .../position.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from magfuse.link import BoardLink
from magfuse.serve.node import NodeClient


def run_gateway(
    link: BoardLink,
    node: NodeClient,
    rate_hz: float,
    count: int | None = None,
    samples: int = 10,
    on_sent: Callable[[dict], None] | None = None,
) -> int:
    """Sample and publish until `count` fingerprints went (None: until interrupted); returns how many."""
    link.hello()
    period = 1.0 / rate_hz
    sent = 0
    next_t = time.monotonic()
    while count is None or sent < count:
        fp = link.sample(sent, n=samples)
        node.send(fp)
        sent += 1
        if on_sent is not None:
            on_sent(fp)
        next_t += period
        time.sleep(max(0.0, next_t - time.monotonic()))
    return sent
