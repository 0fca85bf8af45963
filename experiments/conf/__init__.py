"""Hydra config groups of the app (a package so that Hydra finds it when imported)."""

__all__: list[str] = []
