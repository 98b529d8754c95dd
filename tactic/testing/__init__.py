"""Helpers for tests and examples: tiny datasets, tiny models, fakes of the interfaces.

They live in the package (not under ``tests/``) so that users' own tests can build the same
fixtures. Nothing here is used by the library itself.
"""
