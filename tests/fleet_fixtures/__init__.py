"""Test-only service modules for the supervisor tests (run with ``PYTHONPATH=tests``)."""
