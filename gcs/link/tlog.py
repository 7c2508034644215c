"""Writer of MAVLink telemetry logs (.tlog), readable by pymavlink and MAVProxy tools.

A .tlog is a sequence of records ``[8-byte big-endian µs Unix timestamp][one
MAVLink frame]`` (the format MAVProxy and Mission Planner write and
``pymavlink.mavutil.mavlogfile`` reads). A datagram may carry several frames
(PX4 packs them), so each frame gets its own record with the datagram's
time; bytes that are not a complete frame are not logged (they would break
the reader's framing) but counted. Every write is flushed, so a crash loses
at most the record being written.
"""

from __future__ import annotations

import math
import os
import struct
from typing import Protocol

from gcs.link.framing import Framing
from gcs.steplog import AppendLog

_TIMESTAMP = struct.Struct(">Q")


class TlogWriter(AppendLog):
    """Append MAVLink traffic, incoming and outgoing, to a .tlog file.

    Parameters
    ----------
    path : str or Path
        The file; created (with its directory) if missing, appended to otherwise.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        super().__init__(path, kind="tlog", binary=True)
        self.records = 0
        self.skipped_bytes = 0

    def write(
        self, data: bytes | bytearray, t_unix_s: float, framing: Framing | None = None
    ) -> int:
        """Log the frames of one datagram (either direction) at ``t_unix_s``; return records.
        ``framing``: its frames, if already cut.

        Raises
        ------
        ValueError
            If the writer is closed or the time is not a finite, non-negative Unix time.
        """
        file = self._require_open()
        if not (math.isfinite(t_unix_s) and t_unix_s >= 0):
            raise ValueError(f"t_unix_s must be a finite Unix time, got {t_unix_s}")
        stamp = _TIMESTAMP.pack(round(t_unix_s * 1e6))
        cut = framing or Framing.of(data)
        rest = cut.rest
        chunks = []
        for a, b, is_frame in cut.spans:
            if is_frame:
                chunks.append(stamp)
                chunks.append(bytes(data[a:b]))
            else:
                self.skipped_bytes += b - a
        self.skipped_bytes += len(data) - rest
        if chunks:
            file.write(b"".join(chunks))
            file.flush()
        n = len(chunks) // 2
        self.records += n
        return n


class TlogSink(Protocol):
    """Where a link logs its traffic: :class:`TlogWriter` or :class:`TlogFanout`."""

    def write(
        self, data: bytes | bytearray, t_unix_s: float, framing: Framing | None = None
    ) -> int:
        """Log the frames of one datagram at ``t_unix_s`` (``framing``: its frames, if
        already cut); return the records written."""
        ...


class TlogFanout:
    """A tlog sink that copies every datagram to the writers attached at that moment.

    Links get their sink when they are made and keep it for life; missions come and go
    (:class:`gcs.live.ground_link.GroundLink`), each attaching its own ``mission.tlog``
    for as long as it flies.
    """

    def __init__(self) -> None:
        self._targets: list[TlogWriter] = []
        self.records = 0

    def attach(self, writer: TlogWriter) -> None:
        """Copy traffic to ``writer`` from now on."""
        self._targets.append(writer)

    def detach(self, writer: TlogWriter) -> None:
        """Stop copying to ``writer`` (it stays open)."""
        self._targets.remove(writer)

    def write(
        self, data: bytes | bytearray, t_unix_s: float, framing: Framing | None = None
    ) -> int:
        """Log to every attached writer; the records each of them wrote."""
        n = 0
        cut = framing if framing is not None or not self._targets else Framing.of(data)
        for target in list(self._targets):
            n = target.write(data, t_unix_s, cut)
        self.records += n
        return n
