"""What rasidctl writes for people and their tools: the per-tick CSV recording
(read back for ``plot``), the figures, JSON-ready data."""
