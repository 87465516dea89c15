"""Metrics against closed forms: first- and second-order step responses, integral errors."""

from __future__ import annotations

import numpy as np
import pytest

from agv_env.metrics import ITAE_FAIL_ERROR, channel_metrics, episode_metrics, itae, step_info, thesis_itae

T = np.linspace(0.0, 20.0, 200001)


def test_first_order_step() -> None:
    tau = 0.5
    y = 1 - np.exp(-T / tau)
    info = step_info(T, y, y_final=1.0)
    assert info["rise_time"] == pytest.approx(tau * np.log(9), rel=1e-4)  # 10 -> 90 %
    assert info["settling_time"] == pytest.approx(tau * np.log(50), rel=1e-4)  # 2 % band
    assert info["overshoot"] == 0.0


def test_second_order_underdamped_step() -> None:
    wn, zeta = 4.0, 0.3
    wd = wn * np.sqrt(1 - zeta**2)
    phi = np.arccos(zeta)
    y = 1 - np.exp(-zeta * wn * T) / np.sqrt(1 - zeta**2) * np.sin(wd * T + phi)
    info = step_info(T, y, y_final=1.0)
    assert info["overshoot"] == pytest.approx(100 * np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2)), rel=1e-4)
    assert info["peak_time"] == pytest.approx(np.pi / wd, rel=1e-3)
    # settling: the last time the envelope-modulated error leaves the 2 % band, found numerically
    err = np.abs(y - 1)
    last_out = T[np.flatnonzero(err > 0.02)[-1]]
    assert info["settling_time"] == pytest.approx(last_out, abs=2e-4)
    # rise time 10-90 % by root finding on the closed form
    from scipy.optimize import brentq

    def f(level: float) -> float:
        return brentq(lambda s: 1 - np.exp(-zeta * wn * s) / np.sqrt(1 - zeta**2) * np.sin(wd * s + phi) - level,
                      0, np.pi / wd)

    assert info["rise_time"] == pytest.approx(f(0.9) - f(0.1), rel=1e-4)


def test_step_down_and_offset_are_normalized() -> None:
    y = 3.0 - 2.0 * (1 - np.exp(-T))  # from 3 down to 1
    info = step_info(T, y)
    assert info["rise_time"] == pytest.approx(np.log(9), rel=1e-4)
    assert info["steady_state_value"] == pytest.approx(1.0, abs=1e-6)
    with pytest.raises(ValueError, match="no step"):
        step_info(T, np.ones_like(T))


def test_integral_metrics_closed_forms() -> None:
    e = np.exp(-T)
    m = channel_metrics(T, e)
    assert m["iae"] == pytest.approx(1.0, rel=1e-6)
    assert m["ise"] == pytest.approx(0.5, rel=1e-6)
    assert m["itae"] == pytest.approx(1.0, rel=1e-6)  # int t e^-t
    assert m["itse"] == pytest.approx(0.25, rel=1e-6)  # int t e^-2t
    assert m["max_abs"] == 1.0 and m["final_abs"] == pytest.approx(np.exp(-20.0))
    assert itae(T, np.ones_like(T)) == pytest.approx(200.0)


def test_thesis_itae_and_failure_cost() -> None:
    t = np.linspace(0, 10, 1001)
    j = thesis_itae(t, 0.1 * np.ones_like(t), -0.2 * np.ones_like(t))
    assert j == pytest.approx(0.3 * 50.0)
    failed = thesis_itae(t[:501], np.zeros(501), np.zeros(501), terminated_at=5.0, horizon=10.0)
    assert failed == pytest.approx(ITAE_FAIL_ERROR * 0.5 * (100 - 25))
    early = thesis_itae(t[:201], np.zeros(201), np.zeros(201), terminated_at=2.0, horizon=10.0)
    assert early > failed and np.isfinite(early)


def test_episode_metrics_chattering_and_saturation() -> None:
    t = np.linspace(0, 1, 101)
    u = np.stack([np.where(np.arange(101) % 2, 1.0, -1.0), np.full(101, 12.0)], 1)
    m = episode_metrics(t, np.zeros(101), np.zeros(101), np.full(101, 0.1), u, (12.0, 12.0), terminated=False,
                        compute_times=np.full(100, 1e-5))
    assert m["total_variation"] == [200.0, 0.0]
    assert m["saturation_fraction"] == [0.0, 1.0]
    assert m["effort"][1] == pytest.approx(144.0)
    assert m["lateral_rms"] == pytest.approx(0.1) and m["success"]
    assert m["compute_p99_s"] == pytest.approx(1e-5)
    with pytest.raises(ValueError, match="non-finite"):
        channel_metrics(t, np.full(101, np.nan))
