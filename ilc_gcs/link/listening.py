"""Watching a link: a function called with every message from the target, until it is unsubscribed."""
from __future__ import annotations

from typing import Any, Callable

from .connection import VehicleLink


def subscribe(link: VehicleLink, on_message: Callable[[Any], None]) -> Callable[[], None]:
    """Add ``on_message`` to the link's listeners; returns the function that removes it (safe to call twice)."""
    link.listeners.append(on_message)

    def unsubscribe() -> None:
        if on_message in link.listeners:
            link.listeners.remove(on_message)

    return unsubscribe
