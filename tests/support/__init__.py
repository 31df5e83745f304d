"""Test tooling that does not ship in the wheel: hostile catalogue, mutation campaign, arm acceptance."""
