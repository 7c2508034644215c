"""JSON Lines step log of a live mission: one object per control step, flushed per line.

Each line carries ``t_unix`` (our clock when the step ran, Unix s), ``step``,
the measurements used with their times and ages, ``predicted_sets`` (a list
of position ellipsoids, each ``{"sysid", "t_unix", "center_ned_m",
"shape_m2", ...}``, ``t_unix`` being the instant it predicts), the
half-spaces, the command sent and the solver's status and time. The names are
kept stable so users can join the log with the simulator's truth log
(:mod:`vehicle_sim.truth`) with their own tools; :mod:`gcs.experiments.evaluate` does it.
:class:`AppendLog`, the append-and-flush file under the step log, also carries the
mission's .tlog (:class:`gcs.link.tlog.TlogWriter`).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Self


def jsonable(obj: Any) -> Any:
    """``obj`` with numpy values as lists/floats and non-finite floats as None."""
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if hasattr(obj, "tolist"):
        return jsonable(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


class AppendLog:
    """A log file appended to one record at a time, each flushed; a context manager.

    What :class:`StepLogWriter` and :class:`gcs.link.tlog.TlogWriter` share: the file
    is created with its parent directories (appended to if it exists) and flushed per
    record, so a crash loses at most the record being written.

    Parameters
    ----------
    path : str or Path
        The file.
    kind : str
        What the file is, as named in the error on writing after :meth:`close`.
    binary : bool
        Open in binary mode; else as UTF-8 text.
    """

    def __init__(self, path: str | os.PathLike[str], *, kind: str, binary: bool) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._kind = kind
        # closed in close()
        self._file: IO[Any] | None = (
            open(self.path, "ab") if binary else open(self.path, "a", encoding="utf-8")
        )

    def _require_open(self) -> IO[Any]:
        """The file to write to; ``ValueError`` after :meth:`close`."""
        if self._file is None:
            raise ValueError(f"{self._kind} {self.path} is closed")
        return self._file

    def close(self) -> None:
        """Flush and close the file (idempotent)."""
        if self._file is not None:
            self._file.close()
            self._file = None

    @property
    def closed(self) -> bool:
        """True after :meth:`close`."""
        return self._file is None

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class StepLogWriter(AppendLog):
    """Append step records to a JSON Lines file, flushing after every line.

    Parameters
    ----------
    path : str or Path
        Created with its parent directories; appended to if it exists.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        super().__init__(path, kind="step log", binary=False)
        self.lines = 0

    def write(self, record: Mapping[str, Any]) -> None:
        """Write one record (numpy values converted, NaN/inf as null) and flush."""
        file = self._require_open()
        file.write(json.dumps(jsonable(record), allow_nan=False) + "\n")
        file.flush()
        self.lines += 1


def read_jsonl(path: str | os.PathLike[str]) -> Iterator[dict[str, Any]]:
    """The objects of a JSON Lines file; blank lines and a torn last line are skipped."""
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            text = line.strip()
            if not text:
                continue
            try:
                obj = json.loads(text)
            except json.JSONDecodeError:
                continue  # a line cut off by a crash
            if isinstance(obj, dict):
                yield obj
