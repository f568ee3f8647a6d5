import jax
import numpy as np

import jaxforce as jf


def test_saturation_dead_zone_order():
    d = jf.Drive(u_max=10.0, u_dz=0.3, dac_step=0.0)
    u = np.array([-20.0, -10.0, -0.31, -0.2, 0.0, 0.2, 0.5, 10.0, 50.0])
    out = np.asarray(jf.drive_output(u, d))
    np.testing.assert_allclose(out, [-9.7, -9.7, -0.01, 0.0, 0.0, 0.0, 0.2, 9.7, 9.7], atol=1e-12)


def test_dac_quantises_with_straight_through_gradient():
    d = jf.Drive()  # 16 bit over +-10 V
    step = 20.0 / 2**16
    u = 1.23456789
    out = float(jf.drive_output(u, d))
    assert abs(out / step - round(out / step)) < 1e-9
    assert abs(out - (u - 0.3)) <= step / 2 + 1e-15
    assert float(jax.grad(lambda u: jf.drive_output(u, d))(u)) == 1.0  # straight-through


def test_dead_zone_blocks_gradient_inside():
    assert float(jax.grad(lambda u: jf.drive_output(u, jf.Drive()))(0.1)) == 0.0
