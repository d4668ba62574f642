"""Landscape analysis and figures, computed from record tables only."""
