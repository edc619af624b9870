"""policy package."""

__all__: list[str] = []
