"""Batch an agent's estimates into :class:`~shared.schemas.EstimateLog` messages.

A service appends one row per cycle and gets back a message to publish every
``batch_cycles`` rows. Evaluation tools then receive one message per agent
every half second instead of one per cycle.
"""

from __future__ import annotations

from shared.schemas import AgentId, EstimateLog

#: rows per published batch (25 cycles = 0.5 s)
DEFAULT_BATCH_CYCLES = 25


class EstimateBatcher:
    def __init__(self, what: str, batch_cycles: int = DEFAULT_BATCH_CYCLES) -> None:
        if batch_cycles < 1:
            raise ValueError(f"batch_cycles must be >= 1, not {batch_cycles}")
        self.what = what
        self.batch_cycles = batch_cycles
        self._cycles: list[int] = []
        self._values: list[tuple[float, ...]] = []

    def add(self, agent: AgentId, cycle: int, values: tuple[float, ...]) -> EstimateLog | None:
        """Add one row; the full batch when it is complete, else None."""
        self._cycles.append(cycle)
        self._values.append(tuple(float(v) for v in values))
        if len(self._cycles) < self.batch_cycles:
            return None
        return self.flush(agent)

    def flush(self, agent: AgentId) -> EstimateLog | None:
        """Whatever is pending as one batch (None when empty)."""
        if not self._cycles:
            return None
        log = EstimateLog(agent, self.what, self._cycles, self._values)
        self._cycles, self._values = [], []
        return log
