"""magfuse: indoor 2D positioning of mobile robots from ESP32 RSSI and magnetometer fingerprints."""

__version__ = "0.1.0"
