"""The test suite, a package so that its modules and spawned worker processes import the shared
helpers as ``tests.helpers.*`` from the repository root (``pythonpath = ["."]`` in
pyproject.toml); no test module imports another."""
