"""The log block: the running effort figures against a NumPy brute force over a random sequence, a
written row, and a Log's allocation and trimmed series."""

from __future__ import annotations

import numpy as np
import pytest

from ppc_mj.controllers.base import DIAGNOSTICS
from ppc_mj.errors import ControllerError
from ppc_mj.loop.log import DW, EFFORT, Log, accumulate_into, diagnostic_layout, series_name, write_row_into
from ppc_mj.loop.referee import TRUTH, TW
from ppc_mj.maths import attitude


def _brute_force(us: np.ndarray, dt: float) -> dict[str, float]:
    """The EFFORT figures of a whole sequence us (K, N, 3), written directly."""
    norms = np.linalg.norm(us, axis=2)  # (K, N)
    steps = np.linalg.norm(np.diff(us, axis=0), axis=2)  # (K-1, N)
    return {
        "max_abs_u_B": float(np.max(np.abs(us))),
        "max_norm_u_B": float(np.max(norms)),
        "control_effort": float(np.sum(norms**2) * dt),
        "torque_total_variation": float(np.sum(steps)),
    }


@pytest.mark.parametrize("seed", range(3))
def test_accumulate_matches_the_brute_force_over_a_random_sequence(seed):
    rng = np.random.default_rng(seed)
    k, n, dt = 40, 4, 0.01
    us = rng.normal(scale=rng.uniform(0.1, 5.0), size=(k, n, 3))
    acc = np.zeros(len(EFFORT))
    u_prev = np.full((n, 3), 123.0)  # garbage: the first period has no previous torque
    for step in range(k):
        accumulate_into(acc, us[step], u_prev, dt, step == 0)
        np.testing.assert_array_equal(u_prev, us[step])
    expected = _brute_force(us, dt)
    for name, value in zip(EFFORT, acc, strict=True):
        assert value == pytest.approx(expected[name], rel=1e-12), name


def test_the_running_figures_are_monotone():
    rng = np.random.default_rng(9)
    acc = np.zeros(len(EFFORT))
    u_prev = np.zeros((3, 3))
    last = acc.copy()
    for step in range(30):
        accumulate_into(acc, rng.normal(size=(3, 3)), u_prev, 0.001, step == 0)
        assert np.all(acc >= last)
        last = acc.copy()


def test_one_hand_computed_period():
    u = np.array([[3.0, -4.0, 0.0], [0.0, 1.0, 0.0]])
    prev = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 2.0]])
    acc = np.zeros(len(EFFORT))
    accumulate_into(acc, u, prev.copy(), 0.5, False)
    # max|u| = 4, max |u_i| = 5, sum |u_i|^2 dt = (25 + 1)/2, TV = 5 + 2
    np.testing.assert_allclose(acc, [4.0, 5.0, 13.0, 7.0])


def test_write_row_into_fills_one_row_only():
    n = 3
    log = Log.allocate(5, n)
    rng = np.random.default_rng(1)
    x0, quat, omega = rng.normal(size=3), rng.normal(size=(n, 4)), rng.normal(size=(n, 3))
    truth, diag, u = rng.normal(size=(n, TW)), rng.normal(size=(n, DW)), rng.normal(size=(n, 3))
    write_row_into(2, 0.75, x0, quat, omega, truth, diag, u, *log.arrays())
    assert log.t[2] == 0.75
    for arr, row in zip(log.arrays()[1:], (x0, quat, omega, truth, diag, u), strict=True):
        np.testing.assert_array_equal(arr[2], row)
    for arr in log.arrays():
        assert np.all(np.isnan(np.delete(arr, 2, axis=0)))


def test_allocate_shapes_follow_the_diagnostics():
    log = Log.allocate(7, 4)
    assert DW == sum(DIAGNOSTICS.values()) == 3 + 3 + 3 + 3 + 6 and TW == 9
    assert [a.shape for a in log.arrays()] == [(7,), (7, 3), (7, 4, 4), (7, 4, 3), (7, 4, TW), (7, 4, DW),
                                               (7, 4, 3)]
    wide = Log.allocate(2, 4, diagnostics=diagnostic_layout({"surface": 3, "mode": 1}))
    assert wide.diag.shape == (2, 4, DW + 4) and list(wide.diagnostics)[-2:] == ["surface", "mode"]
    assert Log.row_bytes(4, dw=DW + 4) == sum(a[0].nbytes for a in wide.arrays())
    assert log.rows == 0
    assert all(np.isnan(a).all() for a in log.arrays())


def test_trimmed_splits_diagnostics_and_unwraps_the_attitude():
    n, rows, written = 2, 10, 6
    log = Log.allocate(rows, n)
    rng = np.random.default_rng(4)
    # agent 0 spins about one axis through 180 degrees: its MRP must stay on the continuous branch
    e = np.array([0.0, 0.0, 1.0])
    phis = np.linspace(0.5, 5.0, written)
    diag, truth = rng.normal(size=(written, n, DW)), rng.normal(size=(written, n, TW))
    for k in range(written):
        quat = np.stack([attitude.axis_angle_to_quat(e, phis[k]), attitude.axis_angle_to_quat([1.0, 0, 0], 0.1 * k)])
        quat[0] *= -1.0 if k % 2 else 1.0  # the quaternion's sign carries no meaning
        write_row_into(k, 0.1 * k, np.full(3, k), quat, np.full((n, 3), k), truth[k], diag[k], np.full((n, 3), -k),
                       *log.arrays())
    log.rows = written
    out = log.trimmed(np.zeros((n, 3)))
    np.testing.assert_allclose(out["q"][:, 0], np.tan(phis / 4)[:, None] * e, atol=1e-12)
    np.testing.assert_allclose(out["q"][:, 1, 0], np.tan(0.1 * np.arange(written) / 4), atol=1e-12)
    np.testing.assert_array_equal(out["t"], 0.1 * np.arange(written))
    assert out["q_leader"].shape == (written, 3) and out["u"].shape == (written, n, 3)
    c = 0
    for name, width in DIAGNOSTICS.items():
        np.testing.assert_array_equal(out[series_name(name)], diag[:, :, c:c + width])
        c += width
    c = 0
    for name, width in TRUTH.items():
        np.testing.assert_array_equal(out[name], truth[:, :, c:c + width])
        c += width
    assert set(out) == {"omega", "u", "q", "t", "q_leader", "e", "rho", "xi", "reported_e", "reported_rho",
                        "reported_xi", "tau", "theta_hat"}
    assert not any(np.isnan(v).any() for v in out.values())  # unwritten rows are left out


@pytest.mark.parametrize(("declared", "message"), [
    ({"e": 3}, "diagnostic 'e' is a name the log already has"),
    ({"reported_xi": 3}, "is a name the log already has"),
    ({"my signal": 3}, "is not a Python identifier"),
    ({"ok": 0}, "has width 0"),
    ({"ok": 2.5}, "has width 2.5"),
    ([("ok", 1)], "diagnostics must be a mapping"),
])
def test_a_bad_diagnostics_declaration_is_refused(declared, message):
    with pytest.raises(ControllerError, match=message):
        diagnostic_layout(declared)
