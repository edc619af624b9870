"""mission package."""

__all__: list[str] = []
