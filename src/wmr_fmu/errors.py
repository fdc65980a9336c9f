"""Exceptions for user mistakes: the CLI prints them as one line, never as a traceback."""


class WmrFmuError(Exception):
    """A user-facing error: bad input, a missing file, an FMU that failed.

    The message must name the thing at fault (file, FMU, instance, port, parameter).
    """


def one_line(text: str) -> str:
    """``text`` with control characters (newlines, ...) escaped: messages stay one line even when
    a key or name in the file, or a message from an FMU, contains them."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def indented_lines(text: str) -> str:
    """A multi-line message (an FMU's log message, a traceback) for a log line: control
    characters other than newlines escaped, every line after the first indented, so no line of
    it can pass for one of ours (``wmr-fmu run: error: …``) or overwrite one on a terminal."""
    return "\n    ".join(one_line(line) for line in text.split("\n"))
