"""The application's one error for bad user input, shared by every layer above it."""

__all__ = ["UsageError"]


class UsageError(Exception):
    """Bad user input: one line on stderr, exit status 2."""
