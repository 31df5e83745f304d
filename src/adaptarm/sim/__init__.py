"""adaptarm.sim."""

__all__ = []
