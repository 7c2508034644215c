"""The ``flight`` fixture of the live tests (``tests/conftest.py`` loads this module as a
plugin; test modules import nothing from here)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from tests.conftest import DelaygcsProcess, SimProcess
from tests.helpers.runs import LiveFlight


@pytest.fixture
def flight(
    tmp_path: Path,
    udp_port: Callable[[], int],
    start_sim: Callable[..., SimProcess],
    delaygcs: Callable[..., DelaygcsProcess],
) -> LiveFlight:
    """A mission to fly, logging under the test's ``tmp_path``, its GCS on a free UDP port."""
    return LiveFlight(tmp_path, udp_port(), start_sim, delaygcs)
