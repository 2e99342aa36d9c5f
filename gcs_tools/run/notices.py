"""What the record phase tells the operator from the telemetry (:class:`RecordNotices`): the
STATUSTEXTs worth relaying, with the vehicle's id (whom a held clock waits for, a neighbour's
sample that came late, the plant's separation reports once each), and a vehicle that has sent
nothing for SILENCE_WARNING (a stalled lockstep)."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping

from comms import safety_text
from gcs_tools.link.client import VehicleLink
from gcs_tools.results.safety_report import separation_alert
from gcs_tools.run.progress import StatusLine

SILENCE_WARNING = 10.0  # wall s without any message from a vehicle before saying so
# STATUSTEXTs printed while recording: whom a held clock waits for (the vehicle repeats it every
# few seconds), a neighbour's sample that did not come in time (the run may then differ).
RELAYED_TEXTS = ("Clock held at t=0", "run may differ")  # and the plant's separation reports


class RecordNotices:
    """The notices of one run's links (``links``, filled as they connect); the vehicles in
    ``lost`` (the loss policy's lost_ids) are not warned about."""

    def __init__(self, links: Mapping[int, VehicleLink], lost: set[int],
                 say: Callable[[str], None]) -> None:
        self.links = links
        self.lost = lost
        self.say = say
        self._texts_seen: dict[int, int] = {}  # per vehicle: STATUSTEXTs looked at so far
        self._safety_told: set[str] = set()  # the plant's reports, relayed by both of a pair
        self._silent: set[int] = set()  # vehicles said to be silent, until they speak again

    def check(self, status: StatusLine | None) -> None:
        """Say what is new since the last check; the plant's reports go to the status line's
        alert too."""
        self._warn_silent()
        self._relay_texts(status)

    def _relay_texts(self, status: StatusLine | None) -> None:
        """Print each new STATUSTEXT of RELAYED_TEXTS, with the vehicle's id."""
        for j, link in self.links.items():
            texts = link.statustexts
            n = len(texts)
            for _wall, _severity, text in texts[self._texts_seen.get(j, 0):n]:
                if text.startswith(safety_text.PREFIXES):
                    if text not in self._safety_told:
                        self._safety_told.add(text)
                        self.say(f"plant (via vehicle {j}): {text}")
                        if status is not None:
                            status.alert = separation_alert(self._safety_told)
                elif any(w in text for w in RELAYED_TEXTS):
                    self.say(f"vehicle {j}: {text}")
            self._texts_seen[j] = n

    def _warn_silent(self) -> None:
        """Say once when a vehicle has sent nothing for a while (a stalled lockstep)."""
        now = time.monotonic()
        for j, link in self.links.items():
            if j in self.lost:
                continue
            quiet = now - link.last_rx > SILENCE_WARNING
            if quiet and j not in self._silent:
                self.say(f"warning: no telemetry from vehicle {j} for {SILENCE_WARNING:g} s wall")
                self._silent.add(j)
            elif not quiet:
                self._silent.discard(j)
