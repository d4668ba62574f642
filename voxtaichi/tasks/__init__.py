"""Tasks computed read-only from simulator state."""
