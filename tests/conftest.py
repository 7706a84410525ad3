"""Shared by every test directory.

This file not being in a package, pytest (``prepend`` import mode, the default) puts its
directory, ``tests/``, on ``sys.path`` when it loads it, before any test module: so the test
modules and helpers of every directory import :mod:`_wait` (waiting for a condition instead of
sleeping) from this one place.
"""
