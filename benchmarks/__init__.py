"""flexform's benchmarks: programs that print figures (docs/performance.md quotes them).

Run one from the checkout's root, in its venv::

    .venv/bin/python -m benchmarks.bench_engine [--help] [--tiny]

Each module is one benchmark on the installed ``flexform`` (its public API
where it has one) with ``main(argv)``; ``--tiny`` runs it in seconds, which is
what tests/test_benchmarks.py does in CI so that none can rot. What they share
is in ``benchmarks/_common.py``. Nothing in flexform imports them.
"""
