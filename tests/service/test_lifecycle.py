"""The service's lifecycle helpers without a flight: bounded task ends."""

from __future__ import annotations

import asyncio
import contextlib

from guidance.service import _end_task


async def test_a_task_that_ignores_its_cancel_does_not_hold_up_the_end() -> None:
    """What the TIMESYNC loop did under Python 3.11's wait_for race (issue 4): it ran on
    after its cancel; the flight's end waits for such a task a bounded time only."""
    ran_on = asyncio.Event()
    release = asyncio.Event()

    async def stubborn() -> None:
        while not release.is_set():
            try:
                await asyncio.sleep(10.0)
            except asyncio.CancelledError:
                ran_on.set()  # swallowed, as the race did

    task = asyncio.create_task(stubborn())
    await asyncio.sleep(0)
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    await _end_task(task, 0.2)
    assert 0.15 <= loop.time() - t0 < 1.0
    assert ran_on.is_set() and not task.done()
    release.set()  # let it end now
    task.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await task


async def test_a_task_that_ends_on_cancel_is_awaited() -> None:
    async def polite() -> None:
        await asyncio.sleep(10.0)

    task = asyncio.create_task(polite())
    await asyncio.sleep(0)
    await _end_task(task, 5.0)
    assert task.cancelled()
