"""The one exception type the CLI turns into a one-line message and a non-zero exit."""


class Rest2restError(Exception):
    """Bad input or an impossible request; the message names the file or field."""
