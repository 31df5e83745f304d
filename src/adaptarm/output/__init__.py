"""adaptarm.output."""

__all__ = []
