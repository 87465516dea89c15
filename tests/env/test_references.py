"""Reference paths: geometry, waypoints (array and CSV), projection, and their errors."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import agv_env  # noqa: F401
from agv_env import OBS_INDEX as I
from agv_env import layout as L
from agv_env.references import build_reference, iso3888_2_centreline, load_waypoints


def test_sine_heading_default_is_five_degrees_and_thesis_literal_is_five_radians() -> None:
    ref = build_reference("sine_heading", 10.0)
    assert np.abs(ref.table[:, L.R_PSI]).max() == pytest.approx(np.deg2rad(5.0), rel=1e-4)
    lit = build_reference("sine_heading", 10.0, thesis_literal=True)
    assert np.abs(lit.table[:, L.R_PSI]).max() == pytest.approx(5.0, rel=1e-4)
    # position is the integral of v_d (cos theta_d, sin theta_d): check against quadrature
    t = np.arange(ref.table.shape[0]) * ref.dt
    k = 500
    tt = np.linspace(0, t[k], 20001)
    x = np.trapezoid(30 * np.cos(np.deg2rad(5) * np.sin(tt)), tt)
    assert ref.table[k, L.R_X] == pytest.approx(x, rel=1e-9)
    assert ref.timing == "time"


def test_constant_heading_is_a_pi_over_8_line() -> None:
    ref = build_reference("constant_heading", 20.0)
    angle = np.arctan2(ref.table[-1, L.R_Y], ref.table[-1, L.R_X])
    assert angle == pytest.approx(np.pi / 8)
    assert ref.initial_heading == 0.0


def test_circle_curvature_and_yaw_rate() -> None:
    ref = build_reference("circle", 10.0, radius=40.0, speed=10.0)
    np.testing.assert_allclose(ref.table[:, L.R_KAPPA], 1 / 40.0, rtol=1e-6)
    np.testing.assert_allclose(ref.table[:, L.R_PSID], 10.0 / 40.0, rtol=1e-6)
    steps = np.hypot(*np.diff(ref.table[:, :2], axis=0).T)
    np.testing.assert_allclose(steps, 10.0 * ref.dt, rtol=1e-3)  # traversed at the set speed


def test_iso3888_2_geometry() -> None:
    x = np.array([0.0, 12.0, 25.5, 30.0, 36.5, 49.0, 61.0])
    y, _, _ = iso3888_2_centreline(x, vehicle_width=1.8)
    offset = (1.1 * 1.8 + 0.25) / 2 + 1.0 + (1.8 + 1.0) / 2
    np.testing.assert_allclose(y, [0, 0, offset, offset, offset, 0, 0], atol=1e-12)
    ref = build_reference("double_lane_change", 8.0)
    assert ref.table[:, L.R_Y].max() == pytest.approx(offset, rel=1e-6)


def test_figure_eight_projection_keeps_continuity_at_the_crossing() -> None:
    env = gym.make("agv_env/FigureEight-v0", action_mode="ideal", initial_noise=0.0)
    env.reset(seed=0)
    core = env.unwrapped.core
    # ride the reference exactly: put the vehicle on it each step and check the projection index
    table = core.reference.table
    idx = []
    for k in range(1, 1500):
        s = core.S[0]
        s[L.S_X], s[L.S_Y], s[L.S_PSI] = table[k, L.R_X], table[k, L.R_Y], table[k, L.R_PSI]
        _, _, _, _, info = env.step(np.zeros(2, np.float32))
        idx.append(core.S[0, L.S_IDX])
    steps = np.diff(idx)
    assert np.all(steps > 0) and np.all(steps < 3)  # monotone: never jumps to the other lobe


def test_waypoints_from_array_and_csv(tmp_path: Path) -> None:
    pts = np.array([[0, 0], [20, 0], [40, 5], [60, 15], [80, 20]], float)
    ref = build_reference("waypoints", 15.0, points=pts, speed=8.0)
    # the spline interpolates the waypoints
    for p in pts:
        assert np.hypot(*(ref.table[:, :2] - p).T).min() < 8.0 * ref.dt
    csv = tmp_path / "path.csv"
    csv.write_text("x,y,speed\n" + "\n".join(f"{x},{y},{6 + i}" for i, (x, y) in enumerate(pts)))
    ref_csv = build_reference("waypoints", 20.0, points=str(csv))
    assert ref_csv.table[0, L.R_V] == pytest.approx(6.0) and ref_csv.table[:, L.R_V].max() == pytest.approx(10.0)
    env = gym.make("agv_env/Tracking-v0", scenario="waypoints", points=csv, action_mode="ideal")
    obs, _ = env.reset(seed=0)
    assert obs[I["ref_speed"]] == pytest.approx(6.0)
    curved = build_reference("waypoints", 10.0, points=pts, speed=20.0, speed_profile="curvature",
                             max_lateral_accel=1.0)
    assert curved.table[:, L.R_V].min() < 20.0


@pytest.mark.parametrize(("content", "needle"), [
    ("x,y\n0,0\n1,zero\n", r"path.csv:3: not numbers"),
    ("0,0\n1,1,1\n", r"path.csv:2: expected 2 or 3 columns"),
    ("", "has no rows"),
    ("0,0\n1,0\n2,0\n", "at least 4 points"),
    ("0,0\n1,0\n1,0\n2,0\n3,1\n", "coincide"),
    ("0,0\n1,0\nnan,0\n2,0\n3,1\n", "not finite"),
    ("0,0,1\n1,0,0\n2,0,1\n3,1,1\n", "speed column"),
])
def test_malformed_waypoint_files_give_clear_errors(tmp_path: Path, content: str, needle: str) -> None:
    csv = tmp_path / "path.csv"
    csv.write_text(content)
    with pytest.raises(ValueError, match=needle):
        gym.make("agv_env/Tracking-v0", scenario="waypoints", points=str(csv))


def test_waypoint_errors_for_arrays_and_missing_files(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="needs points="):
        gym.make("agv_env/Tracking-v0", scenario="waypoints")
    with pytest.raises(ValueError, match="shape"):
        build_reference("waypoints", 5.0, points=np.zeros((5, 4)))
    with pytest.raises(ValueError, match="must be numbers"):
        build_reference("waypoints", 5.0, points=[["a", "b"]] * 5)
    with pytest.raises(ValueError, match="cannot read waypoint file"):
        load_waypoints(tmp_path / "missing.csv")
    with pytest.raises(ValueError, match="valid choices: constant, curvature"):
        build_reference("circle", 5.0, speed_profile="fast")
    with pytest.raises(ValueError, match="speed must be"):
        build_reference("circle", 5.0, speed=0.0)


def test_start_up_integrators_equal_scipys_bit_for_bit() -> None:
    """The reference builders integrate without importing scipy at start-up, with scipy's own
    formulas in scipy's order: the tables are the ones scipy gave."""
    from scipy.integrate import cumulative_simpson as simpson
    from scipy.integrate import cumulative_trapezoid as trapezoid

    from agv_env.references import cumulative_simpson, cumulative_trapezoid

    rng = np.random.default_rng(0)
    for n in (5, 6, 1001):
        x = np.cumsum(rng.uniform(0.01, 1.0, n))
        y = rng.normal(size=n)
        np.testing.assert_array_equal(cumulative_simpson(y, x), simpson(y, x=x, initial=0.0))
        np.testing.assert_array_equal(cumulative_trapezoid(y, x), trapezoid(y, x, initial=0.0))


def test_expm_agrees_with_scipy() -> None:
    import scipy.linalg

    from agv_env.dynamics import expm

    rng = np.random.default_rng(1)
    m = rng.normal(size=(30, 4, 4)) * rng.uniform(0.01, 30.0, (30, 1, 1))
    ref = scipy.linalg.expm(m)
    scale = np.abs(ref).max(axis=(1, 2), keepdims=True)
    assert (np.abs(expm(m) - ref) / scale).max() < 1e-12


def test_figure_eight_curvature_peaks_as_documented() -> None:
    # the lemniscate's own curvature, written out here, against the tabulated reference: its
    # corners reach 0.12 1/m, 12 m/s^2 at the 10 m/s default (docs/environments.md)
    a = 40.0
    u = np.linspace(0.0, 2 * np.pi, 200_001)
    dx, dy, ddx, ddy = a * np.cos(u), a * np.cos(2 * u), -a * np.sin(u), -2 * a * np.sin(2 * u)
    kappa = (dx * ddy - dy * ddx) / np.hypot(dx, dy) ** 3
    ref = build_reference("figure_eight", 30.0)
    table = ref.table[:, L.R_KAPPA]
    assert np.abs(table).max() == pytest.approx(np.abs(kappa).max(), rel=2e-3)
    assert np.abs(kappa).max() == pytest.approx(0.12, abs=0.001)
    assert (np.abs(table) * ref.table[:, L.R_V] ** 2).max() == pytest.approx(12.0, abs=0.1)
