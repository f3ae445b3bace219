"""Every error a user can be shown. Each one's ``str()`` is the one-line message that
``rollobs`` prints (``rollobs: error: …``, exit status 2); none of them should ever
reach the user as a traceback. This module imports nothing of the package, so any
layer may raise them."""


class UserError(Exception):
    """Bad input from the user on the command line (a path, an option's value)."""


class ScenarioError(UserError, ValueError):
    """A bad scenario: the message names the file, the key path and the reason."""


class InvalidField(ValueError):
    """A parameter dataclass's field out of range; the scenario loader turns it into a
    ``ScenarioError`` that names the file and the full key path."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field, self.reason = field, reason


class SystemDataError(ValueError):
    """A ``System`` whose data break the paper's class (shape, sign, finiteness)."""


class RecordingError(UserError, ValueError):
    """A recording that cannot be written or read."""


class FiguresError(UserError):
    """Figures that cannot be drawn (matplotlib missing, an unknown format)."""


class ModelFileError(UserError, ValueError):
    """A model file (``--model FILE``) that cannot be loaded: the message names the file
    and the fault (docs/models.md)."""
