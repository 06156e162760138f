"""`magfuse serve`: the centralized mode (docs/serve.md). Nodes publish fingerprints over MQTT, workers
answer with positions, a live map shows them.

  topics      the topic layout and payloads (versioned)       client      one authenticated MQTT v5 client
  broker      Mosquitto's configuration; a broker for tests    positioner  a model, fingerprint -> position
  service     the positioning worker                           node        a node's publishing side
  gateway     a serial node's fingerprints onto MQTT           web         the live map (HTTP, SSE)
  browser     the live map in headless Chromium                cli, demo   the verbs; the simulated fleet demo
"""
