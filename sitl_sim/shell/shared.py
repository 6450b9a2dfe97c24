"""What the shell parts share: the simulated time they read and the link counters."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol


class SimTime(Protocol):
    """The server's simulated time (ticks done × tick)."""

    @property
    def t_s(self) -> float: ...


@dataclass
class WireCounters:
    """Messages handled and refused, packets queued, setpoints taken (for a run summary);
    signed frames refused per verdict (unsigned, bad_signature, replay)."""

    rx_messages: int = 0
    rx_bad: int = 0
    tx_messages: int = 0
    setpoints_received: int = 0
    signing_rejected: dict[str, int] = field(
        default_factory=lambda: {"unsigned": 0, "bad_signature": 0, "replay": 0}
    )
