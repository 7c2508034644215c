"""Delay line: fake-clock tests of delay, jitter, FIFO/reordering and loss; asyncio adapter."""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vehicle_sim.latency import AsyncDelayLine, DelayConfig, DelayLine


def drain(line: DelayLine[int], until_s: float, step_s: float = 1e-3) -> list[tuple[float, int]]:
    """Release everything with a fake clock ticking every ``step_s``; (release time, item)."""
    out = []
    n = math.ceil(until_s / step_s)
    for k in range(n + 1):
        t = k * step_s
        out += [(t, item) for item in line.pop_due(t)]
    return out


@pytest.mark.parametrize("delay_ms", [0.0, 50.0, 100.0, 300.0])
def test_constant_delay_releases_exactly_after_delay(delay_ms: float) -> None:
    line: DelayLine[int] = DelayLine(DelayConfig(delay_ms=delay_ms), np.random.default_rng(0))
    push_times = np.arange(10) * 0.013
    for i, t in enumerate(push_times):
        assert line.push(i, float(t)) == pytest.approx(t + delay_ms * 1e-3)
    assert line.pop_due(push_times[0] + delay_ms * 1e-3 - 1e-9) == []
    released = []
    for i, t in enumerate(push_times):
        released += line.pop_due(float(t) + delay_ms * 1e-3)
        assert released == list(range(i + 1))
    assert len(line) == 0 and line.next_due_s() is None


def test_jitter_spread_is_uniform_in_delay_plus_jitter() -> None:
    cfg = DelayConfig(delay_ms=100.0, jitter_ms=40.0, reorder=True)
    line: DelayLine[int] = DelayLine(cfg, np.random.default_rng(1))
    n = 4000
    dues = np.array([line.push(i, 0.0) for i in range(n)], dtype=float)
    extra_ms = (dues - 0.1) * 1e3
    assert extra_ms.min() >= 0.0 and extra_ms.max() <= 40.0
    # U[0, 40]: mean 20, sd 40/sqrt(12); 5-sigma tolerances on the sample mean
    assert abs(extra_ms.mean() - 20.0) < 5 * (40 / math.sqrt(12)) / math.sqrt(n)
    assert np.std(extra_ms) == pytest.approx(40 / math.sqrt(12), rel=0.05)


@pytest.mark.parametrize(("reorder", "seed"), [(False, 2), (True, 3)])
def test_jitter_overtakes_only_with_reorder(reorder: bool, seed: int) -> None:
    cfg = DelayConfig(delay_ms=20.0, jitter_ms=50.0, reorder=reorder)
    line: DelayLine[int] = DelayLine(cfg, np.random.default_rng(seed))
    for i in range(300):
        line.push(i, i * 1e-3)
    out = [item for _, item in drain(line, 1.0)]
    assert sorted(out) == list(range(300))
    assert (out == list(range(300))) is not reorder


@pytest.mark.parametrize("loss_pct", [0.0, 5.0, 30.0, 100.0])
def test_loss_rate_within_binomial_tolerance(loss_pct: float) -> None:
    line: DelayLine[int] = DelayLine(DelayConfig(loss_pct=loss_pct), np.random.default_rng(4))
    n = 5000
    dropped = sum(line.push(i, 0.0) is None for i in range(n))
    p = loss_pct / 100
    assert abs(dropped - n * p) <= 5 * math.sqrt(n * p * (1 - p)) + 1e-9
    assert line.stats.dropped == dropped and line.stats.pushed == n
    assert len(line.pop_due(0.0)) == n - dropped


def test_set_config_applies_to_later_pushes_only() -> None:
    line: DelayLine[str] = DelayLine(DelayConfig(delay_ms=100.0), np.random.default_rng(5))
    line.push("old", 0.0)
    line.set_config(DelayConfig(delay_ms=10.0))
    # FIFO keeps "new" behind "old" although its own delay is shorter
    assert line.push("new", 0.0) == pytest.approx(0.1)
    line.set_config(DelayConfig(delay_ms=10.0, reorder=True))
    assert line.push("reordered", 0.0) == pytest.approx(0.01)
    assert line.pop_due(0.05) == ["reordered"]
    assert line.pop_due(0.1) == ["old", "new"]


@pytest.mark.parametrize(
    "kwargs",
    [{"delay_ms": -1.0}, {"jitter_ms": math.nan}, {"loss_pct": 101.0}, {"delay_ms": math.inf}],
)
def test_config_rejects_bad_values(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        DelayConfig(**kwargs)  # type: ignore[arg-type]


@settings(max_examples=60, deadline=None)
@given(
    delay=st.floats(0, 500),
    jitter=st.floats(0, 500),
    gaps=st.lists(st.floats(0, 0.05), min_size=1, max_size=40),
    seed=st.integers(0, 2**32 - 1),
)
def test_fifo_property(delay: float, jitter: float, gaps: list[float], seed: int) -> None:
    """Without reordering, release times are monotone and never before push + delay."""
    line: DelayLine[int] = DelayLine(
        DelayConfig(delay_ms=delay, jitter_ms=jitter), np.random.default_rng(seed)
    )
    t = 0.0
    last = -math.inf
    for i, g in enumerate(gaps):
        t += g
        due = line.push(i, t)
        assert due is not None
        assert due >= t + delay * 1e-3 - 1e-12
        assert due <= max(last, t + (delay + jitter) * 1e-3) + 1e-12
        assert due >= last
        last = due
    assert line.pop_due(math.inf) == list(range(len(gaps)))


def test_async_adapter_delivers_on_time_and_in_order() -> None:
    async def main() -> list[tuple[float, int]]:
        loop = asyncio.get_running_loop()
        got: list[tuple[float, int]] = []
        t0 = loop.time()
        line: DelayLine[int] = DelayLine(DelayConfig(delay_ms=60.0), np.random.default_rng(6))
        adl = AsyncDelayLine(line, lambda i: got.append((loop.time() - t0, i)), loop)
        for i in range(5):
            adl.push(i)
            await asyncio.sleep(0.01)
        await asyncio.sleep(0.12)
        adl.close()
        return got

    got = asyncio.run(main())
    assert [i for _, i in got] == list(range(5))
    for t, i in got:
        assert 0.06 + 0.01 * i - 0.002 <= t <= 0.06 + 0.01 * i + 0.02


def test_async_adapter_scales_time() -> None:
    """With time_scale 10 (a 10x speed-up), 500 ms of line time takes 50 ms of loop time."""

    async def main() -> float:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        done = asyncio.Event()
        at: list[float] = []

        def deliver(_: int) -> None:
            at.append(loop.time() - t0)
            done.set()

        line: DelayLine[int] = DelayLine(DelayConfig(delay_ms=500.0), np.random.default_rng(7))
        adl = AsyncDelayLine(
            line, deliver, loop, clock=lambda: (loop.time() - t0) * 10.0, time_scale=10.0
        )
        adl.push(1)
        await asyncio.wait_for(done.wait(), 2.0)
        return at[0]

    assert 0.045 <= asyncio.run(main()) <= 0.08
