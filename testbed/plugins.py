"""Plugin registry (pluggy). Placeholder until the plugin issue lands: no world plugins yet."""

from pathlib import Path


def registered_worlds() -> dict[str, Path]:
    """World files registered by plugins, by name."""
    return {}
