"""Errors the command line turns into one line on stderr: :class:`ConfigError` (exit status 2,
nothing was started or changed) and :class:`RunStopped` (exit status 1, a run stopped safely
mid-way and can be resumed)."""


class ConfigError(ValueError):
    """A bad option or run directory: the message names the key or file and what to do."""


class RunStopped(Exception):
    """A run stopped safely (a non-finite loss, a full disk): the message names the cause, what
    was kept and how to go on."""
