"""adaptarm.scenario."""

__all__ = []
