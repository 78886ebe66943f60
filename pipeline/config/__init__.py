"""Configuration: the table of algorithms, the one option tree, reading and checking values.

Nothing here builds a part or touches a file; every later stage reads a :class:`~pipeline.config.options.Config`."""


def __getattr__(name):
    """0.1.0's ``pipeline.config`` module is :mod:`pipeline.config.resolve` now; its names still
    resolve here, with a DeprecationWarning, until 0.3.0."""
    import importlib
    import warnings

    resolve = importlib.import_module("pipeline.config.resolve")
    if name.startswith("__") or not hasattr(resolve, name):
        raise AttributeError(f"module 'pipeline.config' has no attribute {name!r}")
    warnings.warn(f"pipeline.config.{name} moved to pipeline.config.resolve.{name}",
                  DeprecationWarning, stacklevel=2)
    return getattr(resolve, name)
