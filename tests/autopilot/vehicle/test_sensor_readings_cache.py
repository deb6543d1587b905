"""`SensorReadings` works out staleness and health once a message (issue 23): the same answers
as the plain definitions (re-stated here as they read before) over a long run of messages with
stuck, dropped, invalid and NaN sensors."""
from __future__ import annotations

import math

import numpy as np

from autopilot.vehicle.sensor_readings import TIMEOUT_S, VALUE_FIELDS, SensorReadings, stale_after
from quadwire import signals as sig
from quadwire.signals import RAW_SENSOR_FIELDS

_T_FIELD = {sig.VALID_GYRO: sig.R_T_IMU, sig.VALID_ACCEL: sig.R_T_IMU, sig.VALID_MAG: sig.R_T_MAG,
            sig.VALID_BARO: sig.R_T_BARO, sig.VALID_GNSS: sig.R_T_GNSS}


class PlainReadings:
    """The definitions before the cache: every question recomputed from raw and t_good."""

    def __init__(self):
        self.raw = np.full(len(RAW_SENSOR_FIELDS), math.nan)
        self.raw[sig.R_VALID] = 0.0
        self.k = -1
        self.t_good = {bit: math.nan for bit in VALUE_FIELDS}

    def take(self, k, raw):
        if k <= self.k:
            return
        valid = int(raw[sig.R_VALID])
        for bit, values in VALUE_FIELDS.items():
            t_field = _T_FIELD[bit]
            new_sample = raw[t_field] != self.raw[t_field]
            if valid & bit and new_sample and not np.array_equal(raw[values], self.raw[values]):
                self.t_good[bit] = float(raw[t_field])
        self.raw[:] = raw
        self.k = k

    def stale(self, bit):
        t_good = self.t_good[bit]
        return t_good == t_good and self.raw[_T_FIELD[bit]] - t_good >= stale_after(bit)

    def healthy(self, bit, t):
        t_field = _T_FIELD[bit]
        if not int(self.raw[sig.R_VALID]) & bit:
            return False
        t_sample = self.raw[t_field]
        return t_sample == t_sample and t - t_sample <= TIMEOUT_S[t_field] and not self.stale(bit)


def messages(n: int, seed: int = 3):
    """n boundaries of raw sensors: each sensor at its rate, now and then stuck (the same
    values again), silent, invalid, NaN, or repeated (an old k)."""
    rng = np.random.default_rng(seed)
    raw = rng.standard_normal(len(RAW_SENSOR_FIELDS))
    every = {sig.VALID_GYRO: 1, sig.VALID_ACCEL: 1, sig.VALID_MAG: 2, sig.VALID_BARO: 5, sig.VALID_GNSS: 20}
    mode = {bit: "ok" for bit in every}
    for i in range(n):
        t = 0.01 * (i + 1)
        if i % 37 == 0:
            for bit in every:
                mode[bit] = rng.choice(["ok", "ok", "stuck", "silent", "invalid", "nan"])
        valid = 0
        for bit, period in every.items():
            if mode[bit] != "invalid":
                valid |= bit
            if i % period or mode[bit] == "silent":
                continue
            raw[_T_FIELD[bit]] = t
            if mode[bit] == "ok":
                raw[VALUE_FIELDS[bit]] = rng.standard_normal(raw[VALUE_FIELDS[bit]].size)
            elif mode[bit] == "nan":
                raw[VALUE_FIELDS[bit]] = math.nan
        raw[sig.R_VALID] = float(valid)
        k = 10 * i if i % 53 else 10 * (i - 1)   # now and then an old message again
        yield k, t, raw.copy()


def test_stale_and_healthy_match_the_plain_definitions():
    cached, plain = SensorReadings(), PlainReadings()
    answers, stale, healthy = 0, 0, 0
    for k, t, raw in messages(6000):
        cached.take(k, raw)
        plain.take(k, raw)
        assert all(a == b or (a != a and b != b) for a, b in zip(cached.t_good.values(), plain.t_good.values()))
        for bit in VALUE_FIELDS:
            assert cached.stale(bit) == plain.stale(bit)
            stale += plain.stale(bit)
            for dt in (0.0, 0.05, 0.3, 0.7, 1.2):
                assert cached.healthy(bit, t + dt) == plain.healthy(bit, t + dt)
                healthy += plain.healthy(bit, t + dt)
                answers += 1
    # the run saw stale, healthy and unhealthy sensors
    assert answers == 6000 * 5 * 5
    assert 0 < stale < 6000 * 5 and 0 < healthy < answers
