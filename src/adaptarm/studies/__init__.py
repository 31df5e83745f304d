"""adaptarm.studies."""

__all__ = []
