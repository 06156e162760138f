"""The firmware's pure logic as the host's package magfuse.fw (host/magfuse/fw links here). Only the host runs
this file: it adds the host's half of the wire codec (wirehost) to wire, so every host module decodes what a
node sends."""

from . import wirehost  # noqa: F401
