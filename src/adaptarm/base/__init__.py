"""adaptarm.base."""

__all__ = []
