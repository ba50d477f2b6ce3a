"""Exceptions for input a user can fix; the CLI prints them as one line and exits non-zero."""


class JndlabError(ValueError):
    """Bad input: a file, field or value that is not what was expected.

    The message names the file, field or value and says what was expected.
    """


class MeshError(JndlabError):
    """A mesh file that cannot be used: unreadable, empty, non-finite, or without faces."""


class ParamsError(JndlabError):
    """A parameters file (``params.toml``) with a missing, unknown or invalid field."""
