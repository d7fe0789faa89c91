"""Shared test helpers: gateway processes, training runs, the compose model."""
