"""The one exception type the CLI turns into a one-line message and exit code 2."""


class EplabError(Exception):
    """Bad input or an impossible request, stated in one line for the user."""
