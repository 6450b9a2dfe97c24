"""STATUSTEXT as PX4 sends it: kept in a list for tests and the run summary, logged, and sent
(after a GCS-type HEARTBEAT, if the config says so) in 50-byte chunks with an id when longer."""

from __future__ import annotations

import logging
from typing import Any

from sitl_sim.px4.commander import SEV_WARNING
from sitl_sim.shell.shared import SimTime

log = logging.getLogger("sitl_sim.server")


class StatusTexts:
    """The vehicle's text messages (``mav``: the autopilot component's sender)."""

    def __init__(self, time: SimTime, mav: Any, gcs_only: bool) -> None:
        self.time = time
        self.mav = mav
        self.gcs_only = gcs_only
        self.gcs_seen = False  # set by the dispatcher on a GCS HEARTBEAT
        self.sent: list[tuple[float, int, str]] = []  # (t_s, severity, text), every one
        self._text_id = 0
        self._last_warning_t: dict[str, float] = {}

    def send(self, severity: int, text: str) -> None:
        t = self.time.t_s
        self.sent.append((t, severity, text))
        log.info("sitl-sim t=%.3f: %s", t, text)
        if self.gcs_only and not self.gcs_seen:
            return
        mav = self.mav
        raw = text.encode("utf-8", "replace")
        if len(raw) <= 50:
            mav.send(mav.statustext_encode(severity, raw, 0, 0))
            return
        self._text_id = self._text_id % 65535 + 1
        chunks = [raw[i : i + 50] for i in range(0, len(raw), 50)]
        if len(chunks[-1]) == 50:
            chunks.append(b"")
        for seq, chunk in enumerate(chunks):
            mav.send(mav.statustext_encode(severity, chunk, self._text_id, seq))

    def warn_refused(self, key: str, text: str) -> None:
        """A warning about a refused message, at most once a second per ``key``."""
        t = self.time.t_s
        last = self._last_warning_t.get(key)
        if last is None or t - last >= 1.0:
            self._last_warning_t[key] = t
            self.send(SEV_WARNING, text)
