"""The one exception type the CLI turns into a one-line message and exit code 2."""


class EplabError(Exception):
    """Bad input or an impossible request, stated in one line for the user."""


class WriteError(EplabError):
    """A result computed but not written (a full disk, a folder gone or read-only): exit code 3."""


class ClusterError(EplabError):
    """The scheduler unreachable, or lost during a run (finished tasks kept): exit code 4."""
