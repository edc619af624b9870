"""Benchmarks: ``make bench`` (= ``python -m benchmarks``) runs every ``bench_*.py`` module here.

Each module exposes ``run(quick: bool = False) -> str`` returning one Markdown section (a
``## `` heading, the reproducing command, a table of medians and ratios against a baseline
measured in the same run). ``python -m benchmarks`` writes them, in name order, into
docs/BENCHMARKS.md; ``python -m benchmarks world planner`` runs only those and updates their
sections in place; ``--quick`` does fewer repetitions (smoke check, numbers not for quoting).
"""

__all__: list[str] = []
