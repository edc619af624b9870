"""planner package."""

__all__: list[str] = []
