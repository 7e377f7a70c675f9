"""Dubins paths: the shortest forward-only path between two poses with a minimum turning radius
(Dubins 1957; the six words LSL, RSR, LSR, RSL, RLR, LRL, as in Shkel & Lumelsky 2001).

Hybrid A* uses them as its analytic expansion: near the goal it tries to finish with one, and
keeps it when the whole curve is allowed by the costmap.
"""

from __future__ import annotations

import math

import numpy as np

# Each word: the turn direction of its three segments (+1 left, -1 right, 0 straight).
WORDS = {
    "LSL": (1, 0, 1),
    "RSR": (-1, 0, -1),
    "LSR": (1, 0, -1),
    "RSL": (-1, 0, 1),
    "RLR": (-1, 1, -1),
    "LRL": (1, -1, 1),
}


def _mod(a: float) -> float:
    return a % (2 * math.pi)


def _segments(word: str, alpha: float, beta: float, d: float) -> tuple[float, float, float] | None:
    """Normalised segment lengths (t, p, q) of ``word`` (radius 1), or None if it has none."""
    sa, sb, ca, cb = math.sin(alpha), math.sin(beta), math.cos(alpha), math.cos(beta)
    cab = math.cos(alpha - beta)
    if word == "LSL":
        p2 = 2 + d * d - 2 * cab + 2 * d * (sa - sb)
        if p2 < 0:
            return None
        tmp = math.atan2(cb - ca, d + sa - sb)
        return _mod(-alpha + tmp), math.sqrt(p2), _mod(beta - tmp)
    if word == "RSR":
        p2 = 2 + d * d - 2 * cab + 2 * d * (sb - sa)
        if p2 < 0:
            return None
        tmp = math.atan2(ca - cb, d - sa + sb)
        return _mod(alpha - tmp), math.sqrt(p2), _mod(-beta + tmp)
    if word == "LSR":
        p2 = -2 + d * d + 2 * cab + 2 * d * (sa + sb)
        if p2 < 0:
            return None
        p = math.sqrt(p2)
        tmp = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2, p)
        return _mod(-alpha + tmp), p, _mod(-_mod(beta) + tmp)
    if word == "RSL":
        p2 = d * d - 2 + 2 * cab - 2 * d * (sa + sb)
        if p2 < 0:
            return None
        p = math.sqrt(p2)
        tmp = math.atan2(ca + cb, d - sa - sb) - math.atan2(2, p)
        return _mod(alpha - tmp), p, _mod(beta - tmp)
    if word == "RLR":
        tmp = (6 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8
        if abs(tmp) > 1:
            return None
        p = _mod(2 * math.pi - math.acos(tmp))
        t = _mod(alpha - math.atan2(ca - cb, d - sa + sb) + p / 2)
        return t, p, _mod(alpha - beta - t + p)
    # LRL
    tmp = (6 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8
    if abs(tmp) > 1:
        return None
    p = _mod(2 * math.pi - math.acos(tmp))
    t = _mod(-alpha - math.atan2(ca - cb, d + sa - sb) + p / 2)
    return t, p, _mod(_mod(beta) - alpha - t + p)


def shortest(
    start: tuple[float, float, float], goal: tuple[float, float, float], radius: float
) -> tuple[float, str, tuple[float, float, float]] | None:
    """(length m, word, normalised segment lengths) of the shortest Dubins path from ``start``
    to ``goal`` (x, y, yaw rad); None only for degenerate input."""
    dx, dy = goal[0] - start[0], goal[1] - start[1]
    d = math.hypot(dx, dy) / radius
    theta = _mod(math.atan2(dy, dx)) if d > 1e-9 else 0.0
    alpha, beta = _mod(start[2] - theta), _mod(goal[2] - theta)
    best = None
    for word in WORDS:
        seg = _segments(word, alpha, beta, d)
        if seg is not None and (best is None or sum(seg) < sum(best[1])):
            best = (word, seg)
    if best is None:
        return None
    return sum(best[1]) * radius, best[0], best[1]


def sample(
    start: tuple[float, float, float],
    word: str,
    segments: tuple[float, float, float],
    radius: float,
    step_m: float,
) -> np.ndarray:
    """(N, 3) poses (x, y, yaw) every ~``step_m`` along a Dubins path, the goal included."""
    x, y, yaw = start
    out = [np.array([[x, y, yaw]])]
    for turn, length in zip(WORDS[word], segments, strict=True):
        metres = length * radius
        n = max(int(math.ceil(metres / step_m)), 1)
        s = metres * np.arange(1, n + 1) / n
        if turn == 0:
            part = np.column_stack([x + s * math.cos(yaw), y + s * math.sin(yaw), np.full(n, yaw)])
        else:
            yaws = yaw + turn * s / radius
            xs = x + radius * turn * (np.sin(yaws) - math.sin(yaw))
            ys = y + radius * turn * (math.cos(yaw) - np.cos(yaws))
            part = np.column_stack([xs, ys, yaws])
        out.append(part)
        x, y, yaw = part[-1]
    return np.concatenate(out)
