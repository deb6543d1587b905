"""The shared noise blocks (`sitl.noise_blocks`) are the plant's own generator's stream to the bit."""
import numpy as np

from sitl.noise_blocks import SHARED_BLOCKS, NoiseStream
from sitl.plant import Plant


def own_blocks(seed, rows, n):
    rng = np.random.Generator(np.random.PCG64(seed))
    return [rng.standard_normal((rows, 9)) for _ in range(n)]


def test_streams_of_a_seed_share_the_first_blocks_then_draw_on_alone():
    want = own_blocks(11, 7, SHARED_BLOCKS + 3)
    a, b = NoiseStream(11, 9), NoiseStream(11, 9)
    got_a = [a.next_block(7) for _ in range(SHARED_BLOCKS + 3)]
    got_b = [b.next_block(7) for _ in range(SHARED_BLOCKS + 3)]
    for i, w in enumerate(want):
        assert np.array_equal(got_a[i], w) and np.array_equal(got_b[i], w)
    assert got_a[0] is got_b[0] and got_a[SHARED_BLOCKS - 1] is got_b[SHARED_BLOCKS - 1]
    assert got_a[SHARED_BLOCKS] is not got_b[SHARED_BLOCKS]  # past the table: each its own generator


def test_another_block_size_or_seed_is_another_stream():
    assert np.array_equal(NoiseStream(11, 9).next_block(5), own_blocks(11, 5, 1)[0])
    assert not np.array_equal(NoiseStream(12, 9).next_block(5), NoiseStream(11, 9).next_block(5))


def test_a_seed_of_none_is_not_shared():
    a, b = NoiseStream(None, 9), NoiseStream(None, 9)
    assert not np.array_equal(a.next_block(4), b.next_block(4))


def test_a_plant_measures_its_own_generators_noise():
    plant = Plant(seed=4)
    noise = own_blocks(4, Plant.NOISE_BLOCK, 2)
    sample = plant.new_sample()
    for k in range(Plant.NOISE_BLOCK + 2):
        plant.measure(sample)
        row = noise[k // Plant.NOISE_BLOCK][k % Plant.NOISE_BLOCK]
        assert sample[1] == plant.state[6] + plant._sigma[0] * row[0]
        plant.k += 1
