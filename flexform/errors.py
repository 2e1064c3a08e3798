"""The errors a user can act on, shared by every command.

``flexform`` (cli/main.py) prints any of them as one line,
``flexform COMMAND: error: ...``, and exits with status 2 for a
:class:`UsageError` and 1 for a :class:`RunFailedError`; nothing else prints them.
"""


class UsageError(Exception):
    """A problem the user can fix (a bad flag, file or scenario): exit status 2."""


class RunFailedError(RuntimeError):
    """The run could not go on (a swarm that never came up): exit status 1."""


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM) during a swarm run, after what was recorded so far was
    written: ``result`` holds it (its ``reached`` says how far it got)."""

    def __init__(self, result: object) -> None:
        super().__init__("interrupted")
        self.result = result


class FieldError(ValueError):
    """A rule on one field of a declared format is broken (flexform/schema.py):
    ``str(err)`` is 'field: reason', the field a dotted key path."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}" if field else reason)
        self.field, self.reason = field, reason
