"""MCAP run logs: Foxglove messages, the crash-safe recorder, the reader and the provenance record."""
