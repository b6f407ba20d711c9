"""The errors a CLI reports in one line with exit code 2: the user's input was wrong, not the code."""


class UsageError(ValueError):
    """Bad input: the message says what was wrong and what is allowed."""


class ConfigError(UsageError):
    """A bad override, key or value, or a bad sweep file."""


class CorruptFileError(UsageError):
    """A file on disk is truncated or damaged; the message names it and how to rebuild it."""


class MissingDependencyError(UsageError):
    """An optional package a chosen setting needs is not installed; the message gives the command that fixes it."""
