"""Slow, obviously correct float64 references for the simulator's dense steps.

Per-ray Python loops over primitives; no vectorization tricks, no shared code with the
implementation under test.
"""

import math

import numpy as np

EPS = 1e-3


def _roots(a, b, c):
    """Real roots of a t^2 + b t + c = 0 (a may be 0)."""
    if abs(a) < 1e-15:
        if abs(b) < 1e-15:
            return []
        return [-c / b]
    disc = b * b - 4 * a * c
    if disc < 0:
        return []
    s = math.sqrt(disc)
    return [(-b - s) / (2 * a), (-b + s) / (2 * a)]


def ground_z(coef, x, y):
    z0, sx, sy, k, ax, ay, c = coef
    return z0 + sx * x + sy * y + k * (ax * x + ay * y - c) ** 2


def ray_ground(o, d, coef):
    """Smallest t > EPS with o + t d on the ground (bisection-refined root of the quadratic)."""
    z0, sx, sy, k, ax, ay, c = coef
    q0 = ax * o[0] + ay * o[1] - c
    q1 = ax * d[0] + ay * d[1]
    a = -k * q1 * q1
    b = d[2] - sx * d[0] - sy * d[1] - 2 * k * q0 * q1
    cc = o[2] - ground_z(coef, o[0], o[1])
    ts = [t for t in _roots(a, b, cc) if t > EPS]
    return min(ts) if ts else math.inf


def ray_box(o, d, center, half, yaw):
    """Entry distance into an oriented box (inf if missed or if the entry is behind EPS)."""
    R = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
    lo = R.T @ (np.asarray(o, float) - center)
    ld = R.T @ np.asarray(d, float)
    tn, tf = -math.inf, math.inf
    for i in range(3):
        if abs(ld[i]) < 1e-15:
            if abs(lo[i]) > half[i]:
                return math.inf
            continue
        t1 = (-half[i] - lo[i]) / ld[i]
        t2 = (half[i] - lo[i]) / ld[i]
        tn = max(tn, min(t1, t2))
        tf = min(tf, max(t1, t2))
    if tn <= tf and tn > EPS:
        return tn
    return math.inf


def ray_cylinder(o, d, cxy, z_range, r):
    """Entry distance into a capped vertical cylinder; inf if missed, entered behind EPS, or
    if the origin is inside."""
    px, py = o[0] - cxy[0], o[1] - cxy[1]
    a = d[0] ** 2 + d[1] ** 2
    if a > 1e-15:
        roots = _roots(a, 2 * (px * d[0] + py * d[1]), px * px + py * py - r * r)
        if not roots:
            return math.inf
        lo, hi = min(roots), max(roots)
    else:
        if px * px + py * py > r * r:
            return math.inf
        lo, hi = -math.inf, math.inf
    if abs(d[2]) > 1e-15:
        za, zb = (z_range[0] - o[2]) / d[2], (z_range[1] - o[2]) / d[2]
        lo, hi = max(lo, min(za, zb)), min(hi, max(za, zb))
    elif not z_range[0] <= o[2] <= z_range[1]:
        return math.inf
    return lo if lo <= hi and lo > EPS else math.inf


def ray_sphere(o, d, c, r):
    p = np.asarray(o, float) - c
    roots = _roots(float(d @ d), 2 * float(p @ d), float(p @ p) - r * r)
    return min(roots) if roots and min(roots) > EPS else math.inf


def cast(origins, dirs, boxes, cylinders, spheres, ground_coef, t_max):
    """Reference nearest hit: returns (t, kind, index) arrays (kind codes as in raycast)."""
    n = len(origins)
    t_out = np.full(n, math.inf)
    kind = np.zeros(n, int)
    index = np.full(n, -1)
    for i in range(n):
        o, d = np.asarray(origins[i], float), np.asarray(dirs[i], float)
        best, bk, bi = t_max, 0, -1
        if ground_coef is not None:
            t = ray_ground(o, d, ground_coef)
            if t < best:
                best, bk, bi = t, 1, -1
        for j, (c, h, y) in enumerate(boxes):
            t = ray_box(o, d, np.asarray(c, float), np.asarray(h, float), float(y))
            if t < best:
                best, bk, bi = t, 2, j
        for j, (c, zr, r) in enumerate(cylinders):
            t = ray_cylinder(o, d, c, zr, r)
            if t < best:
                best, bk, bi = t, 3, j
        for j, (c, r) in enumerate(spheres):
            t = ray_sphere(o, d, np.asarray(c, float), r)
            if t < best:
                best, bk, bi = t, 4, j
        if bk:
            t_out[i], kind[i], index[i] = best, bk, bi
    return t_out, kind, index


def all_candidate_ts(o, d, boxes, cylinders, spheres, ground_coef):
    """Every primitive's hit distance for one ray (to detect near ties)."""
    ts = []
    if ground_coef is not None:
        ts.append(ray_ground(o, d, ground_coef))
    ts += [ray_box(o, d, np.asarray(c, float), np.asarray(h, float), float(y)) for c, h, y in boxes]
    ts += [ray_cylinder(o, d, c, zr, r) for c, zr, r in cylinders]
    ts += [ray_sphere(o, d, np.asarray(c, float), r) for c, r in spheres]
    return sorted(ts)
