"""Exceptions shared by every layer.

``InputError`` is the one a user can cause (bad file, wrong columns, NaN, too short a log): the
CLI prints its message on one line and exits with code 2; the HTTP API answers 4xx with it as the
JSON detail. Its message must name the problem (the column, the row, the limit).
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad user input: the message says what is wrong and where, in one line."""

    def __init__(self, message: str, status_code: int = 400) -> None:
        super().__init__(message)
        self.status_code = status_code


class OverLimit(InputError):
    """A log past a limit its reader was given (413): its text's bytes or its samples, which a
    server sets from its own limits (so its message can say how to raise them)."""

    def __init__(self, message: str) -> None:
        super().__init__(message, status_code=413)


class TooManySamples(OverLimit):
    """A log with more samples than the reader was allowed (413); the message names the limit."""

    @classmethod
    def rows(cls, name: str, limit: int, rows: int | None = None) -> TooManySamples:
        """The refusal of the text log ``name``: its ``rows`` when known."""
        if rows is None:
            return cls(f"{name}: more than {limit} rows (the limit)")
        return cls(f"{name}: {rows} rows, more than the limit of {limit}")


class NotIdentifiable(InputError):
    """A noise term cannot be identified from this log (too short for its slope)."""


class MissingDependency(InputError):
    """An optional package a feature needs is not installed (e.g. vqf, ahrs).

    Attributes:
        package: the PyPI name to install.
        extra: the imulab extra that brings it ("bench"), or None.
    """

    def __init__(self, feature: str, package: str, extra: str | None = None) -> None:
        how = (
            f"pip install 'imulab[{extra}]' (or pip install {package})"
            if extra
            else (f"pip install {package}")
        )
        super().__init__(f"{feature} needs the {package} package: {how}")
        self.package = package
        self.extra = extra


def one_line(exc: BaseException, limit: int | None = None) -> str:
    """What ``exc`` says on one line (a library's message may span many: pyarrow ends some in a
    line break, rosbags quotes whole message definitions), cut to ``limit`` characters."""
    text = " ".join(str(exc).split())
    if limit is not None and len(text) > limit:
        return text[: limit - 3] + "..."
    return text
