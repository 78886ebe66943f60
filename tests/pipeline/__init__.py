"""Tests of pipeline/ (evaluation, reporting, compare, the frozen 0.1.0 run included)."""
