"""The plant's sensor-noise stream, its first blocks drawn once a process for every plant of a seed.

A plant draws its measurement noise in blocks of standard normal numbers from
``numpy.random.Generator(PCG64(seed))``, block after block (`sitl.plant.Plant.take_noise`).
Every plant of one seed draws the same blocks, so a process that flies many flights of one
seed (`gcs paper` flies ~250 of seed 0, a tuning 80) drew the same numbers again in every
flight: 7 ms of a 60 ms flight. `NoiseStream` hands out the first `SHARED_BLOCKS` blocks of a
(seed, block size) from a table drawn once, and then a generator of its own positioned after
them: the same stream to the bit as the plant's own generator gave.
"""
from __future__ import annotations

import threading

import numpy as np

SHARED_BLOCKS = 80
"""Blocks of a stream kept for the other plants of its seed: 80 blocks of 1024 steps are 82 s
at 1 kHz, longer than the paper's 65 s flights (5.9 MB a stream of 9 numbers a step)."""
SHARED_STREAMS = 4
"""Streams (seed, block size) kept; the oldest is dropped for a fifth."""

_TABLES: dict = {}  # (seed, rows, columns) -> (blocks drawn so far, the generator after them)
_LOCK = threading.Lock()  # Dask workers fly in threads


class NoiseStream:
    """Blocks of standard normal numbers of one seed, in the order of one generator's draws.

    Parameters
    ----------
    seed : int
        Seed of the PCG64 generator.
    columns : int
        Numbers a row (a step).
    """

    def __init__(self, seed: int, columns: int):
        self.seed = seed
        self.columns = columns
        self._drawn = 0  # blocks handed out
        self._rng = None  # the stream's own generator, once past the shared blocks
        if not isinstance(seed, (int, np.integer)):  # None or entropy: a stream of its own, not shared
            self._rng = np.random.Generator(np.random.PCG64(seed))

    def next_block(self, rows: int) -> np.ndarray:
        """The next block (rows x columns). A shared block: read it, never write it."""
        if self._rng is None:
            block, self._rng = _shared_block((int(self.seed), rows, self.columns), self._drawn)
            if block is not None:
                self._drawn += 1
                return block
        self._drawn += 1
        return self._rng.standard_normal((rows, self.columns))


def _shared_block(key: tuple, i: int):
    """(block i of the stream `key`, None) while i < SHARED_BLOCKS, else (None, a new generator
    positioned after the shared blocks). A stream drawn in blocks of another size is another
    table: a generator's stream does not depend on the block size, but the blocks do."""
    seed, rows, columns = key
    with _LOCK:
        table = _TABLES.get(key)
        if table is None:
            while len(_TABLES) >= SHARED_STREAMS:
                del _TABLES[next(iter(_TABLES))]
            table = _TABLES[key] = ([], np.random.Generator(np.random.PCG64(int(seed))))
        blocks, rng = table
        while len(blocks) <= i and len(blocks) < SHARED_BLOCKS:
            blocks.append(rng.standard_normal((rows, columns)))
        if i < len(blocks):
            return blocks[i], None
        own = np.random.Generator(np.random.PCG64(seed))
        own.bit_generator.state = rng.bit_generator.state
        return None, own
