"""adaptarm.model."""

__all__ = []
