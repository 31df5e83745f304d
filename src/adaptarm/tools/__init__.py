"""adaptarm.tools."""

__all__ = []
