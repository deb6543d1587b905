"""Helpers for the MAVSDK-Python (3.x, asyncio) tests."""
from __future__ import annotations

import asyncio


async def first(aiter, predicate, timeout):
    """The first item of an async stream with ``predicate(item)`` true; asyncio.TimeoutError
    after `timeout` [s]."""
    async def scan():
        async for x in aiter:
            if predicate(x):
                return x
    return await asyncio.wait_for(scan(), timeout)
