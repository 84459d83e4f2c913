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
