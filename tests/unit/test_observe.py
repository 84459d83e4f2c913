import jax.numpy as jnp
import numpy as np

from sphjax import observe


def _layer(dp=0.005, length=0.2, height=0.05):
    gx, gy = np.meshgrid(dp * (np.arange(round(length / dp)) + 0.5),
                         dp * (np.arange(round(height / dp)) + 0.5))
    pos = jnp.asarray(np.stack([gx.ravel(), gy.ravel()], 1))
    return pos, jnp.full(len(pos), dp * dp), jnp.ones(len(pos), bool)


def test_column_thickness_of_a_flat_layer_is_its_height_up_to_the_back_wall():
    pos, vol, mask = _layer()
    b = 0.013
    x0 = jnp.array([0.0005, 0.004, 0.01, 0.05, 0.1])
    h = np.asarray(observe.sediment_height(pos, vol, mask, x0, b))
    np.testing.assert_allclose(h, 0.05, rtol=0.03)
    # without the wall's renormalisation the station at the wall reads about half the layer
    bare = np.asarray(observe.sediment_height(pos, vol, mask, x0, b, walls=(-jnp.inf, jnp.inf)))
    assert 0.45 < bare[0] / 0.05 < 0.6 and abs(bare[3] / h[3] - 1) < 1e-6


def test_column_thickness_follows_a_step_in_the_layer():
    pos, vol, mask = _layer()
    mask = jnp.asarray(np.asarray(pos[:, 1]) < np.where(np.asarray(pos[:, 0]) < 0.1, 0.05, 0.02))
    h = np.asarray(observe.sediment_height(pos, vol, mask, jnp.array([0.05, 0.15]), 0.013))
    np.testing.assert_allclose(h, [0.05, 0.02], rtol=0.03)


def test_per_frame_reads_every_frame_as_the_reading_of_each_frame_alone():
    from sphjax.plot import per_frame

    pos, vol, mask = _layer()
    rng = np.random.default_rng(0)
    frames = np.asarray(pos)[None] + rng.normal(0.0, 0.002, (4,) + pos.shape).astype(np.float32)
    vols = np.asarray(vol)[None] * rng.uniform(0.9, 1.1, (4, len(vol))).astype(np.float32)
    x0, b = np.array([0.02, 0.1, 0.15]), 0.013
    got = per_frame(observe.sediment_height, frames, vols, sediment=mask, x0=x0, b=b)
    want = [observe.sediment_height(jnp.asarray(p), jnp.asarray(v), mask, x0, b)
            for p, v in zip(frames, vols)]
    assert got.shape == (4, 3)  # (frames, stations)
    np.testing.assert_allclose(got, np.stack(want), rtol=1e-5)
    fronts = per_frame(observe.front, frames, dp=0.005)
    assert np.array_equal(fronts, [float(observe.front(jnp.asarray(p), 0.005)) for p in frames])
