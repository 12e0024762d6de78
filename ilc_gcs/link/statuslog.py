"""A bounded log of STATUSTEXTs that keeps ``mark = len(log)`` ... ``log[mark:]`` working in long runs."""
from __future__ import annotations

from collections import deque
from typing import Iterator, overload


class StatusLog:
    """The newest ``maxlen`` STATUSTEXTs as (monotonic time, text), numbered by arrival.

    ``len()`` counts every text that ever arrived and indices are arrival numbers, so
    ``mark = len(log)`` ... ``log[mark:]`` is what came since the mark even after the oldest
    entries were dropped; iterating gives the kept ones, oldest first. Older entries than the
    kept window are gone: a slice simply starts at the oldest kept, an index raises IndexError.
    """

    def __init__(self, maxlen: int) -> None:
        self._items: deque[tuple[float, str]] = deque(maxlen=maxlen)
        self._count = 0

    def append(self, item: tuple[float, str]) -> None:
        self._items.append(item)
        self._count += 1

    @property
    def first_kept(self) -> int:
        """Arrival number of the oldest kept entry."""
        return self._count - len(self._items)

    def __len__(self) -> int:
        return self._count

    def __iter__(self) -> Iterator[tuple[float, str]]:
        return iter(self._items)

    @overload
    def __getitem__(self, index: int) -> tuple[float, str]: ...

    @overload
    def __getitem__(self, index: slice) -> list[tuple[float, str]]: ...

    def __getitem__(self, index: int | slice) -> tuple[float, str] | list[tuple[float, str]]:
        lo = self.first_kept
        if isinstance(index, slice):
            start, stop, step = index.indices(self._count)
            return [self._items[i - lo] for i in range(start, stop, step) if i >= lo]
        i = index + self._count if index < 0 else index
        if not lo <= i < self._count:
            raise IndexError(f"status text {index} is not kept (kept: {lo}..{self._count - 1})")
        return self._items[i - lo]
