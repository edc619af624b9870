"""estimators package."""

__all__: list[str] = []
