"""adaptarm.control."""

__all__ = []
