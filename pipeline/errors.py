"""Errors the command line turns into one line on stderr and exit status 2."""


class ConfigError(ValueError):
    """A bad option or run directory: the message names the key or file and what to do."""
