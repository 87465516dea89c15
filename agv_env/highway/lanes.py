"""The ego lane's centreline, taken from a highway-env road at reset as a polyline.

The reference of the highway-env scenarios: from the ego's projection on its lane, the lane's
centreline followed through the road network (same lane id where the next segment has it; where
two segments overlap, the next one is joined at the projection of the last point), long
enough for the episode, with heading, curvature and a speed profile, so no step searches lanes.
Beyond the network's last node the centreline continues straight.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

DS_LANE = 0.5  # arc-length step of the sampled centreline [m]
KAPPA_SMOOTHING = 5.0  # moving-average window of the curvature [m]: lane joins have small kinks


@dataclass(frozen=True)
class Centreline:
    """A sampled lane centreline.

    :param s: arc length from the start [m], (n,)
    :param x: position [m], (n,)
    :param y: position [m], (n,)
    :param psi: heading, unwrapped [rad], (n,)
    :param kappa: curvature dpsi/ds, smoothed over ``KAPPA_SMOOTHING`` [1/m], (n,)
    :param lane: index into ``lanes`` of the lane each sample lies on, (n,)
    :param lanes: the highway-env lane indices ``(from, to, id)`` followed
    """

    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    psi: np.ndarray
    kappa: np.ndarray
    lane: np.ndarray
    lanes: tuple[tuple[str, str, int], ...]


def sample_lane(lane: Any, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centreline points (n, 2) [m] and headings (n,) [rad] of a highway-env lane at the
    longitudinal coordinates ``s`` [m] (its ``position(s, 0)`` and ``heading_at(s)``, vectorized
    for straight, sine and circular lanes)."""
    from highway_env.road.lane import CircularLane, SineLane, StraightLane

    s = np.asarray(s, dtype=np.float64)
    if isinstance(lane, SineLane):  # before StraightLane: it is one
        arg = lane.pulsation * s + lane.phase
        offset = lane.amplitude * np.sin(arg)
        pts = lane.start + s[:, None] * lane.direction + offset[:, None] * lane.direction_lateral
        return pts, lane.heading + np.arctan(lane.amplitude * lane.pulsation * np.cos(arg))
    if isinstance(lane, StraightLane):
        return lane.start + s[:, None] * lane.direction, np.full(s.shape, float(lane.heading))
    if isinstance(lane, CircularLane):
        phi = lane.direction * s / lane.radius + lane.start_phase
        pts = lane.center + lane.radius * np.stack([np.cos(phi), np.sin(phi)], axis=1)
        return pts, phi + np.pi / 2 * lane.direction
    pts = np.array([lane.position(float(v), 0.0) for v in s]).reshape(len(s), 2)
    return pts, np.array([float(lane.heading_at(float(v))) for v in s])


def _next_lane(network: Any, index: tuple[str, str, int]) -> tuple[str, str, int] | None:
    """The segment after ``index`` in the network, on the same lane id where it has one."""
    _, to, lane_id = index
    nexts = network.graph.get(to)
    if not nexts:
        return None
    nxt = next(iter(nexts))
    count = len(nexts[nxt])
    return (to, nxt, min(int(lane_id), count - 1))


def centreline(network: Any, lane_index: tuple[str, str, int], s0: float, length: float) -> Centreline:
    """The centreline from longitudinal coordinate ``s0`` [m] of lane ``lane_index`` on, over
    at least ``length`` [m] of arc length."""
    pts: list[np.ndarray] = []
    heads: list[np.ndarray] = []
    owners: list[np.ndarray] = []
    lanes: list[tuple[str, str, int]] = []
    index: tuple[str, str, int] | None = (lane_index[0], lane_index[1], int(lane_index[2]))
    start = float(s0)
    travelled = 0.0
    while index is not None and travelled < length and len(lanes) < 10_000:
        lane = network.get_lane(index)
        end = float(lane.length)
        if end - start > 1e-6:
            n = max(2, int(np.ceil((end - start) / DS_LANE)) + 1)
            p, h = sample_lane(lane, np.linspace(start, end, n))
            if pts:  # the join: drop a first point that repeats the last one
                p, h = p[1:], h[1:]
            pts.append(p)
            heads.append(h)
            owners.append(np.full(len(p), len(lanes)))
            travelled += float(np.sum(np.hypot(*np.diff(p, axis=0).T))) if len(p) > 1 else 0.0
            lanes.append(index)
        index = _next_lane(network, index)
        start = 0.0
        if index is not None and pts:  # lanes of a join may overlap (racetrack-v1's do): no step back
            start = max(0.0, float(network.get_lane(index).local_coordinates(pts[-1][-1])[0]))
    if not pts:
        raise ValueError(f"lane {lane_index} has no length left after s = {s0:.2f} m")
    xy = np.concatenate(pts)
    psi = np.unwrap(np.concatenate(heads))
    lane_of = np.concatenate(owners)
    missing = length - _arc(xy)[-1]
    if missing > 0:  # continue straight along the last heading
        n = int(np.ceil(missing / DS_LANE)) + 1
        d = DS_LANE * np.arange(1, n + 1)
        ext = xy[-1] + d[:, None] * np.array([np.cos(psi[-1]), np.sin(psi[-1])])
        xy = np.concatenate([xy, ext])
        psi = np.concatenate([psi, np.full(n, psi[-1])])
        lane_of = np.concatenate([lane_of, np.full(n, lane_of[-1])])
    s = _arc(xy)
    keep = np.concatenate([[True], np.diff(s) > 1e-9])  # joins that repeat a point
    s, xy, psi, lane_of = s[keep], xy[keep], psi[keep], lane_of[keep]
    kappa = np.gradient(psi, s)
    width = max(1, round(KAPPA_SMOOTHING / DS_LANE))
    if len(kappa) > width:
        pad = np.pad(kappa, (width // 2, width - 1 - width // 2), mode="edge")
        kappa = np.convolve(pad, np.ones(width) / width, mode="valid")
    return Centreline(s, xy[:, 0].copy(), xy[:, 1].copy(), psi, kappa, lane_of, tuple(lanes))


def _arc(xy: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])


def speed_profile(kappa: np.ndarray, s: np.ndarray, speed: float, profile: str, max_lateral_accel: float,
                  max_longitudinal_accel: float) -> np.ndarray:
    """The reference speed along the centreline [m/s]: ``speed`` (``"constant"``), or capped at
    sqrt(a_lat / |kappa|) in bends and joined at most ``max_longitudinal_accel`` (``"curvature"``)."""
    v = np.full(s.shape, float(speed))
    if profile == "constant":
        return v
    v = np.minimum(v, np.sqrt(max_lateral_accel / np.maximum(np.abs(kappa), 1e-9)))
    ds = np.diff(s)
    two_a = 2.0 * max_longitudinal_accel
    out = v.tolist()
    for j in range(1, len(out)):  # accelerate at most a_long
        out[j] = min(out[j], (out[j - 1] ** 2 + two_a * ds[j - 1]) ** 0.5)
    for j in range(len(out) - 2, -1, -1):  # brake at most a_long
        out[j] = min(out[j], (out[j + 1] ** 2 + two_a * ds[j]) ** 0.5)
    return np.array(out)
