"""Stage timing that waits for the device: ``with timer("gridding", result): ...``.

JAX dispatch is asynchronous, so a timer that does not block on the stage's outputs measures
dispatch, not work. ``StageTimer.stage`` blocks on whatever the ``with`` body hands to
``mark``; wall-clock seconds accumulate per stage name (a stage entered twice adds up).
"""

import contextlib
import time
from collections.abc import Iterator
from typing import Any


def block(tree: Any) -> Any:
    """Blocks until every JAX array in ``tree`` is computed; returns ``tree``."""
    import jax

    for leaf in jax.tree_util.tree_leaves(tree):
        if hasattr(leaf, "block_until_ready"):
            leaf.block_until_ready()
    return tree


class StageTimer:
    """Accumulates wall-clock seconds per stage name, in first-seen order."""

    def __init__(self):
        self.seconds: dict[str, float] = {}
        self._pending: list[Any] = []

    def mark(self, tree: Any) -> Any:
        """Registers outputs to block on when the current stage ends; returns them."""
        self._pending.append(tree)
        return tree

    @contextlib.contextmanager
    def stage(self, name: str) -> Iterator["StageTimer"]:
        self._pending = []
        t0 = time.perf_counter()
        try:
            yield self
            block(self._pending)
        finally:
            self._pending = []
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - t0

    def total(self) -> float:
        return sum(self.seconds.values())
