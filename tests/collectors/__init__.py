"""Tests of collectors/ (the Ray nodes and weight pusher included)."""
