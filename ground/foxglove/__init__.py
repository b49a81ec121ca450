"""The swarm in Foxglove: a live WebSocket view (``goalswap foxglove``, started by
``goalswap up``) and the same Foxglove channels in recordings (docs/foxglove.md)."""

DEFAULT_PORT = 8765  # Foxglove's own default for its WebSocket connection
PORT_TRIES = 20  # a taken port: the next of this many is tried

__all__ = ["DEFAULT_PORT", "PORT_TRIES"]
