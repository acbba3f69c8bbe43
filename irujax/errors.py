"""One exception family for everything a user can get wrong.

Every error names the file (when there is one) and the field (the JSON key, PCD header entry,
CLI flag or config path) it is about, so that the CLI can print a single line such as::

    irujax: error: data/calib/camera_intrinsic/000003.json: cam_K: expected 9 numbers, got 6

and exit non-zero without a traceback. Library code raises these; it never prints.
"""

from pathlib import Path


class IrujaxError(Exception):
    """Base of all errors caused by user input, data or configuration.

    Args:
      message: what is wrong, in one line, without the path or field.
      path: the file or directory the error is about, if any.
      field: the key, header entry, flag or config path inside it, if any.
    """

    exit_code = 2

    def __init__(self, message: str, *, path: str | Path | None = None, field: str | None = None):
        self.message = message
        self.path = None if path is None else Path(path)
        self.field = field
        super().__init__(str(self))

    def __str__(self) -> str:
        parts = []
        if self.path is not None:
            parts.append(str(self.path))
        if self.field:
            parts.append(self.field)
        parts.append(self.message)
        return one_line(": ".join(parts))

    def __reduce__(self):
        return (_rebuild, (type(self), self.message, self.path, self.field))


def one_line(text: str) -> str:
    """``text`` with every non-printable character escaped, so that it is one line.

    File names and JSON keys come from user data and may hold newlines, carriage returns,
    terminal escapes or lone surrogates (undecodable file names); an error message must stay
    a single printable line whatever they hold.

    >>> one_line("image/\\n0.jpg: \\x1b[31mred")
    'image/\\\\n0.jpg: \\\\x1b[31mred'
    """
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii")
                   for c in text)


def _rebuild(cls, message, path, field):
    return cls(message, path=path, field=field)


class DataFormatError(IrujaxError):
    """A file exists but its content is malformed (bad JSON, PCD header, JPEG, map string)."""


class MissingDataError(IrujaxError):
    """A file, key or directory that the layout requires is not there."""


class CalibrationError(DataFormatError):
    """A calibration file parses but its values are unusable (NaN, singular, reflected, ...)."""


class PairingError(IrujaxError):
    """Images and point clouds of a sequence cannot be paired within the tolerance."""


class ConfigError(IrujaxError):
    """A configuration value, override or CLI flag is invalid."""


class OutputExistsError(IrujaxError):
    """The output path exists and overwriting it was not asked for (``--force``)."""
