"""Tests of losses/ (its networks included)."""
