"""The error a user can fix: bad settings, a dataset that cannot be curated as asked, an
output that would overwrite something. The command line prints its message as one
`error:` line and exits with status 2; anything else is a bug and keeps its traceback."""


class UsageError(ValueError):
    """Bad input; the message names the problem and the fix."""
