"""The sensor block against the NumPy attitude maths: noise rotation, continuous MRP branch, x_dot = Z omega."""

from __future__ import annotations

import numpy as np

from ppc_mj.loop.sensors import Sensors
from ppc_mj.maths.attitude import Z, mrp_to_quat, quat_multiply, quat_to_mrp, small_rotation


def test_measurement_matches_the_numpy_reference(random_mrp):
    """sense_into equals quat_to_mrp(quat * small_rotation(noise), reference) and Z(x)(omega + noise) to
    round-off (measured 2.2e-16), on both MRP branches."""
    rng = np.random.default_rng(7)
    x_true = random_mrp(rng, 40)
    quat = mrp_to_quat(x_true)
    omega = rng.normal(size=(40, 3))
    att, rate = 1e-2 * rng.normal(size=(40, 3)), 1e-3 * rng.normal(size=(40, 3))
    ref = x_true + 1e-3
    meas = Sensors(ref).read(quat, omega, att, rate)
    x = quat_to_mrp(quat_multiply(quat, small_rotation(att)), reference=ref)
    assert np.allclose(meas.x, x, atol=1e-13, rtol=1e-13)
    assert np.allclose(meas.omega_B, omega + rate, atol=0, rtol=0)
    assert np.allclose(meas.x_dot, np.einsum("nij,nj->ni", Z(x), omega + rate), atol=1e-13, rtol=1e-13)


def test_branch_follows_the_previous_reading():
    """A rotation through 180 degrees keeps a continuous MRP (no shadow switch), as the controller needs."""
    axis = np.array([0.0, 0.0, 1.0])
    sensors = Sensors(np.zeros((1, 3)))
    for angle in np.linspace(0.0, 1.5 * np.pi, 60):
        quat = np.array([[np.cos(angle / 2), *(np.sin(angle / 2) * axis)]])
        x = sensors.read(quat, np.zeros((1, 3))).x[0]
        assert np.allclose(x, np.tan(angle / 4) * axis, atol=1e-12)  # the shadow would be -cot(angle/4) axis
