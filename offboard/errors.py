"""User-facing errors of the offboard's shell (`aerotool offboard`)."""


class UsageError(Exception):
    """A user mistake on the offboard's command line or in its input files: one line; the
    `aerotool` command maps it to exit code 2."""
