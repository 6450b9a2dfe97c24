"""The one exception root of cargo-dq, and the context it carries.

Every error that the project raises on purpose derives from `CargoDqError`, so the CLIs catch
one type and print one line: `str(err)` reads ``file:line: field: message`` (or
``link: message``) from whatever context the raiser knew. Subclasses keep their own names
(`MissionError`, `TransportError`, ...) so callers can still catch the narrow case.
"""

from __future__ import annotations

from typing import Any


class CargoDqError(Exception):
    """An error with the context a user needs to act on it: which file, field and link."""

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        line: int | None = None,
        field: str | None = None,
        link: str | None = None,
    ) -> None:
        self.message = message
        self.file = file
        self.line = line
        self.field = field
        self.link = link
        super().__init__(self._render())

    def __reduce__(self) -> tuple[Any, ...]:
        # Exception pickles as cls(*args), which loses the context and breaks subclasses with
        # their own __init__ signature; rebuild from the attributes instead (Monte Carlo
        # workers send errors across processes)
        return (_restore, (type(self), self.args, dict(self.__dict__)))

    def _render(self) -> str:
        where = []
        if self.file is not None:
            where.append(self.file if self.line is None else f"{self.file}:{self.line}")
        if self.field is not None:
            where.append(self.field)
        if self.link is not None:
            where.append(self.link)
        return ": ".join([*where, self.message])


def _restore(cls: type[CargoDqError], args: tuple[Any, ...], state: dict[str, Any]) -> CargoDqError:
    err = cls.__new__(cls)
    err.args = args
    err.__dict__.update(state)
    return err
