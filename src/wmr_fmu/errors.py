"""Exceptions for user mistakes: the CLI prints them as one line, never as a traceback."""


class WmrFmuError(Exception):
    """A user-facing error: bad input, a missing file, an FMU that failed.

    The message must name the thing at fault (file, FMU, instance, port, parameter).
    """
