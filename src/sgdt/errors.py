"""Errors that reach the user, each with the exit status the CLI returns for it.

Exit statuses are part of the CLI contract:
  0 success / valid plan, 1 invalid plan, 2 unreadable input, 3 unsolvable problem,
  4 timed out, 5 unsupported PDDL or engine, 6 missing or broken model / resource, or an
  output that cannot be written (a full disk);
  the CLI adds 70 for an internal error (a bug) and 130 for an interrupt.
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_INVALID = 1
EXIT_INPUT = 2
EXIT_UNSOLVABLE = 3
EXIT_TIMEOUT = 4
EXIT_UNSUPPORTED = 5
EXIT_RESOURCE = 6


class SgdtError(Exception):
    """Base of every error sgdt raises on purpose; ``exit_code`` is the CLI's status."""

    exit_code = EXIT_INPUT

    def __init__(self, message: str, *, source: str | None = None, line: int | None = None):
        self.message = message
        self.source = source
        self.line = line
        super().__init__(self.__str__())

    def __str__(self) -> str:
        where = ""
        if self.source:
            where = f"{self.source}:{self.line}: " if self.line else f"{self.source}: "
        return f"{where}{self.message}"


class InputError(SgdtError):
    """A file, plan or text that cannot be read as what it should be."""

    exit_code = EXIT_INPUT


class UnsolvableError(SgdtError):
    exit_code = EXIT_UNSOLVABLE


class PlanningTimeout(SgdtError):
    exit_code = EXIT_TIMEOUT


class UnsupportedError(SgdtError):
    exit_code = EXIT_UNSUPPORTED


class ResourceError(SgdtError):
    """A model file, checkpoint or dataset that is missing, corrupt or mismatched."""

    exit_code = EXIT_RESOURCE
