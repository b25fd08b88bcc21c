"""The connect/close life cycle every device, node and server shares (lerobot-style)."""

from __future__ import annotations

from types import TracebackType
from typing import Self


class Lifecycle:
    """``connect()`` / ``close()``, and a context manager that always pairs them.

    Subclasses implement both; ``close()`` must be idempotent, since ``__exit__`` calls it
    after failures as well.
    """

    def connect(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        self.connect()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
