"""Offline analysis of recorded missions: ``python -m mission.analyze logs/<run-id>/``."""

__all__: list[str] = []
