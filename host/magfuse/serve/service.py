"""The positioning service: answers every node's fingerprints with positions over MQTT (docs/serve.md).

    svc = Service(broker_host, port, "serve", password, "lab", Positioner.from_bundle("model.json"),
                  group="workers", worker="w1").start()
    svc.stats()            # answered and refused per node, the reasons
    svc.stop()

It subscribes to magfuse/<site>/+/fingerprint, through the shared subscription $share/<group>/... when a
group is given, so that several workers split the nodes' fingerprints between them (the broker hands each
message to one member of the group). Each payload is decoded as one wire FINGERPRINT frame; one that is not,
or that the model cannot place, is counted against its node and answered on .../refused with the reason, and
the next one is served as usual. A position is published on the topic of the node whose topic the
fingerprint came on, echoing its point_seq and frame seq.
"""

from __future__ import annotations

import threading
import time
from collections import Counter, defaultdict

from magfuse.serve.client import Client
from magfuse.serve.positioner import Positioner
from magfuse.serve.topics import (
    Refused,
    fingerprint_topic,
    node_of,
    position_payload,
    read_fingerprint,
    refused_payload,
    shared,
    topic,
)


class Service:
    def __init__(
        self,
        host: str,
        port: int,
        user: str,
        password: str,
        site: str,
        positioner: Positioner,
        group: str | None = None,
        worker: str = "w1",
    ):
        self.site, self.positioner, self.worker = site, positioner, worker
        self.answered: Counter[str] = Counter()
        self.refused: Counter[str] = Counter()
        self.reasons: defaultdict[str, Counter[str]] = defaultdict(Counter)
        self._lock = threading.Lock()
        sub = shared(group, fingerprint_topic(site, "+"))
        self.client = Client(
            host, port, user, password, f"magfuse-serve-{site}-{worker}", [(sub, 1)], self._on
        )

    def start(self, timeout_s: float = 10.0) -> Service:
        self.client.start(timeout_s)
        return self

    def stop(self) -> None:
        self.client.stop()

    def __enter__(self) -> Service:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _on(self, topic_name: str, payload: bytes) -> None:
        node = node_of(topic_name, self.site, "fingerprint")
        if node is None:  # the subscription names only such topics: a broker bug, not a node's fault
            return
        try:
            frame_seq, fp = read_fingerprint(payload)
            xy, cov = self.positioner.locate(fp)
        except Refused as exc:
            with self._lock:
                self.refused[node] += 1
                self.reasons[node][str(exc).split(":")[0]] += 1
                n = self.refused[node]
            self.client.publish(
                topic(self.site, node, "refused"), refused_payload(node, str(exc), n, self.worker)
            )
            return
        out = position_payload(
            node, fp["point_seq"], frame_seq, xy, cov, self.positioner.method, self.worker, time.time()
        )
        self.client.publish(topic(self.site, node, "position"), out)
        with self._lock:
            self.answered[node] += 1

    def stats(self) -> dict:
        with self._lock:
            return {
                "worker": self.worker,
                "answered": dict(self.answered),
                "refused": dict(self.refused),
                "reasons": {n: dict(c) for n, c in self.reasons.items()},
            }
