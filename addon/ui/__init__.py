"""Operators and panels (one operator per module)."""
