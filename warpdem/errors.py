"""Errors that reach the user as one clear line (the CLI prints them and exits with code 2)."""

from __future__ import annotations


class WarpdemError(Exception):
    """Base class of warpdem's own errors."""


class SceneError(WarpdemError, ValueError):
    """Bad input: names the file (when known), the key and what is allowed."""

    def __init__(self, message: str, key: str | None = None, file: str | None = None):
        super().__init__(message)
        self.message = message
        self.key = key
        self.file = file

    def located(self, key: str | None = None, file: str | None = None) -> "SceneError":
        """The same error with a key prefix (outermost first) and/or the file filled in."""
        if key and self.key:
            full_key = self.key if self.key.startswith(key) else f"{key}.{self.key}"
        else:
            full_key = key or self.key
        return SceneError(self.message, key=full_key, file=file or self.file)

    def __str__(self) -> str:
        where = ": ".join(part for part in (self.file, self.key) if part)
        return f"{where}: {self.message}" if where else self.message


class SimulationError(WarpdemError, RuntimeError):
    """A run that cannot go on (non-finite state, neighbour lists past their limit, ...)."""
