"""The one error type for user mistakes: the CLI prints it as one line and exits 2."""


class SkyrouteError(ValueError):
    """Bad input from the user or a file (not a bug in skyroute)."""
