import importlib


def test_packages_import():
    for name in ("envs", "collectors", "losses", "pipeline"):
        assert importlib.import_module(name).__doc__
