"""Per-step cost of message authentication in the two compiled 1 kHz cycles, in one process
(no Zenoh, no scheduler): the plant's `sitl.cycle.command_cycle` (checks the COMMAND's tag,
signs the next SAMPLE) and the controller's `autopilot.shells.fc_shell._answer_cycle` (checks the
SAMPLE's tag, signs the COMMAND), each called through its entry point as the shells do,
without a key and with one, taking turns; best of 15 runs of 20,000 steps each.

    python bench/tag_cost.py
"""
import os
import time

import numpy as np

from autopilot.shells.fc_shell import _answer_cycle
from gcs_tools.paper_flights import load_scenario
from quadwire import mac, wire
from quadwire.compiled import bound
from sitl.cycle import FlightRecorder, command_cycle

sc = load_scenario("surveillance")
N = 20000


def plant_cost(key):
    plant = sc.plant(seed=0)
    rec = FlightRecorder(N + 1, False, plant.state)
    msg = bytearray(wire.SAMPLE_SIZE)
    u8 = np.frombuffer(msg, np.uint8)
    noise, row = plant.take_noise()
    cmds = [key.sign(wire.encode_command(7, k, np.array([plant.params.hover_thrust, 0, 0, 0.0]))) for k in range(N)]
    cyc = bound(command_cycle, 7, key.words, False, plant.memory, rec.rows, u8,
                then=(bytes(wire.COMMAND_SIZE), 0, 0, np.zeros((1, 9)), 0))
    t = time.perf_counter()
    for k in range(N):
        cyc(cmds[k], k, 0, noise, row)
    return (time.perf_counter() - t) / N


def fc_cost(key):
    fc = sc.flight_controller("lmi")
    answer = bytearray(wire.encode_command(0, 0, np.zeros(4)))
    sample = np.zeros(10)
    cyc = bound(_answer_cycle, np.frombuffer(answer, np.uint8), sample, key.words, fc.outer_every,
                *fc.compiled_step_arrays(), then=(bytes(wire.SAMPLE_SIZE), 0, 0, 0))
    v = np.zeros(wire.N_SENSOR)
    msgs = []
    for k in range(N):
        v[0] = k * 1e-3
        msgs.append(key.sign(wire.encode_sample(7, k, v)))
    t = time.perf_counter()
    for k in range(N):
        cyc(msgs[k], k, 7, k)
    return (time.perf_counter() - t) / N


none, keyed = mac.BusKey(None), mac.BusKey(os.urandom(16))
for name, f in (("plant command_cycle", plant_cost), ("autopilot _answer_cycle", fc_cost)):
    a = b = float("inf")
    for _ in range(15):  # taking turns: the host's swings hit both alike
        a = min(a, f(none))
        b = min(b, f(keyed))
    print(f"{name}: unauthenticated {a*1e6:.3f} us, keyed {b*1e6:.3f} us, tag cost {(b-a)*1e9:+.0f} ns a step")
