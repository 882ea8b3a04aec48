"""User-facing errors of the plant's shell (`aerotool plant`)."""


class UsageError(Exception):
    """A user mistake on the plant's command line or in its input files: one line; the
    `aerotool` command maps it to exit code 2."""
