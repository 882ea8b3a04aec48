"""User-facing errors of the `aerotool` command."""


class UsageError(Exception):
    """A user mistake on the command line or in an input file: one line, exit 2."""
