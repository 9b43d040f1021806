"""Benchmarks behind ``somik bench``: one module per area, each with ``run(quick: bool) -> dict``
that prints its figures and returns them (name -> value)."""
