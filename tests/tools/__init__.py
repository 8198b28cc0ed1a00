"""Tests of the tooling in ``tools/``."""
