"""Benchmarks of uam-atm: one module per benchmark.

Each module defines
    NAME: str            the name given to ``bench/run`` (e.g. ``'orca-circle'``)
    DESCRIPTION: str     one line for ``bench/run --list``
    run(quick: bool) -> list[dict]
                         one record per configuration: its parameters and its figures,
                         the figures under keys that carry their unit
                         (``steps_per_s``, ``us_per_agent_step``, ``replan_ms``, ``rss_mb``).
Benchmarks print progress to stderr; the runner prints the table of records.
"""
