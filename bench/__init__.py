"""Benchmarks: each `python -m bench.NAME` measures one section of BENCHMARKS.md."""

__all__: list[str] = []
