"""Errors that holo2d reports to the user as one line (exit code 2)."""


class InputError(ValueError):
    """Bad input from the user: unreadable file, impossible geometry, bad option.

    The message is one line that names the problem and the fix.  The command
    line prints it as ``holo2d: error: <message>`` and exits with code 2.
    """
