"""A second, independent implementation of the pdm-open scores, for tests/evaluation/test_pdm_open.py to compare
against rctad.evaluation.protocols on random plans. It shares no code with the toolkit's version and is
written the other way round wherever there is one: scalar loops per proposal and step, the tracker's
least-squares fits as stacked `lstsq` systems instead of regularised normal equations, the lateral LQR
from the response of the linear system stepped explicitly, Savitzky-Golay values from polynomial fits
of each window, corners by rotation matrices, point tests with Polygon.contains(Point).

Rules: NAVSIM v1.1 (pdm_scorer.py, pdm_comfort_metrics.py, batch_lqr.py, batch_kinematic_bicycle.py),
with the toolkit's documented substitutions (nuScenes ego box and wheel base, human reference for EP).
"""
from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon

DT, WB = 0.1, 2.588
LEN, WID, AXLE_TO_CENTRE = 4.084, 1.85, 1.443


def _ang(a):
    return math.atan2(math.sin(a), math.cos(a))


def interpolate(plan, heading):
    """(6, 2), (6,) at 0.5 s -> list of 31 (x, y, heading) at 0.1 s, origin first."""
    pts = [(0.0, 0.0, 0.0)] + [(float(p[0]), float(p[1]), float(h)) for p, h in zip(plan, heading)]
    unwrapped = [pts[0][2]]
    for p in pts[1:]:
        unwrapped.append(unwrapped[-1] + _ang(p[2] - unwrapped[-1]))
    out = []
    for i in range(31):
        seg, frac = divmod(i, 5)
        if seg == 6:
            seg, frac = 5, 5
        a, b = pts[seg], pts[seg + 1]
        w = frac / 5.0
        out.append((a[0] + w * (b[0] - a[0]), a[1] + w * (b[1] - a[1]),
                    _ang(unwrapped[seg] + w * (unwrapped[seg + 1] - unwrapped[seg]))))
    return out


def _lstsq(a, y, penalty_rows):
    stacked = np.vstack([a, penalty_rows])
    rhs = np.concatenate([y, np.zeros(len(penalty_rows))])
    return np.linalg.lstsq(stacked, rhs, rcond=None)[0]


def profiles(poses):
    """31 poses -> velocity (30,) and curvature (30,) by regularised least squares."""
    m = len(poses) - 1
    a = np.zeros((2 * m, m))
    y = np.zeros(2 * m)
    for i in range(m):
        c, s = math.cos(poses[i][2]), math.sin(poses[i][2])
        y[2 * i], y[2 * i + 1] = poses[i + 1][0] - poses[i][0], poses[i + 1][1] - poses[i][1]
        for row, f in ((2 * i, c), (2 * i + 1, s)):
            a[row, 0] = f * DT
            a[row, 1:i + 1] = f * DT * DT
    jerk = np.zeros((m - 2, m))
    for k in range(m - 2):
        jerk[k, k + 1], jerk[k, k + 2] = -1.0, 1.0
    sol = _lstsq(a, y, math.sqrt(1e-4) * jerk)
    vel = np.array([sol[0] + DT * sol[1:i + 1].sum() for i in range(m)])
    b = np.zeros((m, m))
    yh = np.array([_ang(poses[i + 1][2] - poses[i][2]) for i in range(m)])
    for i in range(m):
        b[i, 0] = vel[i] * DT
        b[i, 1:i + 1] = vel[i] * DT * DT
    reg = np.diag([math.sqrt(1e-10)] + [math.sqrt(1e-2)] * (m - 1))
    sol = _lstsq(b, yh, reg)
    curv = np.array([sol[0] + DT * sol[1:i + 1].sum() for i in range(m)])
    return vel, curv


def _lateral_step(x, v, k, u):
    e, he, st = x
    return (e + v * DT * he, he + v * DT * st / WB - v * k * DT, st + DT * u)


def controller(ref, vel, curv, idx, s):
    """One tracking command (acceleration, steering rate) at step idx from state s (dict)."""
    rx, ry, rh = ref[idx]
    dx, dy = s["x"] - rx, s["y"] - ry
    lat0 = (-dx * math.sin(rh) + dy * math.cos(rh), _ang(s["h"] - rh), s["steer"])
    n = len(vel)
    j = min(idx + 10, n - 1)
    v_ref, v0 = vel[j], s["v"]
    ks = [curv[idx + i] if idx + i < j else curv[j] for i in range(10)]
    if v_ref <= 0.2 and v0 <= 0.2:
        return -0.5 * (v0 - v_ref), 0.0
    acc = -(1.0 * 10.0 * (v0 - v_ref)) / (1.0 * 10.0 * 1.0 + 1.0)   # lever 1 s, q 10, r 1
    vs = [v0 + acc * DT * i for i in range(10)]

    def run(x, u):
        for i in range(10):
            x = _lateral_step(x, vs[i], ks[i], u)
        return np.array(x)
    free = run(lat0, 0.0)
    gain = run(lat0, 1.0) - free
    free[1:] = np.arctan2(np.sin(free[1:]), np.cos(free[1:]))
    q = np.array([1.0, 10.0, 0.0])
    return acc, -float((gain * q * free).sum() / ((gain * q * gain).sum() + 1.0))


def rollout(plan, heading, v0, a0):
    ref = interpolate(plan, heading)
    vel, curv = profiles(ref)
    s = {"x": 0.0, "y": 0.0, "h": 0.0, "v": v0, "a": a0, "steer": 0.0}
    out = [dict(s)]
    for idx in range(30):
        acc_cmd, rate_cmd = controller(ref, vel, curv, idx, s)
        acc = s["a"] + DT / (DT + 0.2) * (acc_cmd - s["a"])
        target = s["steer"] + DT * rate_cmd
        new_steer = s["steer"] + DT / (DT + 0.05) * (target - s["steer"])
        rate = (new_steer - s["steer"]) / DT
        nxt = {"x": s["x"] + s["v"] * math.cos(s["h"]) * DT, "y": s["y"] + s["v"] * math.sin(s["h"]) * DT,
               "h": _ang(s["h"] + s["v"] * math.tan(s["steer"]) / WB * DT), "v": s["v"] + acc * DT, "a": acc,
               "steer": min(max(s["steer"] + rate * DT, -math.pi / 3), math.pi / 3)}
        s = nxt
        out.append(dict(s))
    return out


def corners(s):
    """FL, RL, RR, FR of the ego box at state s."""
    rot = np.array([[math.cos(s["h"]), -math.sin(s["h"])], [math.sin(s["h"]), math.cos(s["h"])]])
    c = np.array([s["x"], s["y"]]) + rot @ [AXLE_TO_CENTRE, 0.0]
    return [c + rot @ [LEN / 2 * a, WID / 2 * b] for a, b in ((1, 1), (-1, 1), (-1, -1), (1, -1))], c


def _angle_to(s, pt):
    d = np.array(pt) - [s["x"], s["y"]]
    return math.degrees(math.acos(np.clip(np.dot([math.cos(s["h"]), math.sin(s["h"])], d / np.linalg.norm(d)), -1, 1)))


def _near(polys, box):
    """The polygons whose bounds overlap box (x0, y0, x1, y1): a speed-up that changes no answer."""
    return [p for p in polys if not (p.bounds[0] > box[2] or p.bounds[2] < box[0] or p.bounds[1] > box[3]
                                     or p.bounds[3] < box[1])]


_BOUNDS: dict = {}
_REF: dict = {}     # the reference rollout's NC x DAC, once per rollout (speed only)


def _step_bounds(world, t):
    """(K, 4) bounds of the footprints at step t, computed once per world (speed only)."""
    key = (id(world), t)
    if key not in _BOUNDS:
        _BOUNDS[key] = [p.bounds for p in world.polygons[t]]
    return _BOUNDS[key]


def _overlap(a, b):
    return not (a[0] > b[2] or a[2] < b[0] or a[1] > b[3] or a[3] < b[1])


def score(traj, ref_traj, world, line):
    """Scores of one rollout against the world; ref_traj is the reference rollout for EP's normaliser."""
    xy = np.array([c for s in traj + ref_traj for c in corners(s)[0]])
    box = (*(xy.min(axis=0) - 0.5), *(xy.max(axis=0) + 0.5))   # every corner and rear axle lies inside
    drivable, lanes, junctions = (_near(g, box) for g in (world.drivable, world.lanes, world.intersections))
    for g in drivable + lanes + junctions:
        shapely.prepare(g)   # speed only

    def areas(s):
        cs, _ = corners(s)
        off = any(not any(p.contains(Point(*c)) for p in drivable) for c in cs)
        counts = [sum(l.contains(Point(*c)) for c in cs) for l in lanes]
        multi = sum(n > 0 for n in counts) > 1 and all(n != 4 for n in counts)
        return multi, off

    def nc_dac(tr):
        ar = [areas(s) for s in tr]
        nc, skip = 1.0, set()
        for t, s in enumerate(tr):
            cs, _ = corners(s)
            ego = Polygon(cs)
            eb = ego.bounds
            for tok, poly, pb in zip(world.tokens[t], world.polygons[t], _step_bounds(world, t)):
                if tok in skip or not _overlap(pb, eb) or not ego.intersects(poly):
                    continue
                tr_ = world.tracks[tok]
                if abs(s["v"]) <= 0.05:
                    kind = "stopped_ego"
                elif not tr_.is_agent or tr_.speed <= 0.05:
                    kind = "stopped_track"
                elif _angle_to(s, (poly.centroid.x, poly.centroid.y)) > 150:
                    kind = "rear"
                elif LineString([cs[0], cs[3]]).intersects(poly):
                    kind = "front"
                else:
                    kind = "lateral"
                if kind in ("front", "stopped_track") or (kind == "lateral" and (ar[t][0] or ar[t][1])):
                    nc = min(nc, 0.0 if tr_.is_agent else 0.5)
                else:
                    skip.add(tok)
        return nc, 0.0 if any(a[1] for a in ar) else 1.0, ar

    nc, dac, ar = nc_dac(traj)
    ttc, skip = 1.0, set()
    for t, s in enumerate(traj):
        if abs(s["v"]) < 5e-3:
            continue
        cs, _ = corners(s)
        junction = any(p.contains(Point(s["x"], s["y"])) for p in junctions)
        for k in (0, 3, 6, 9):
            shift = np.array([math.cos(s["h"]), math.sin(s["h"])]) * abs(s["v"]) * k * DT
            ego = Polygon([c + shift for c in cs])
            eb = ego.bounds
            for tok, poly, pb in zip(world.tokens[t + k], world.polygons[t + k], _step_bounds(world, t + k)):
                if tok in skip or not _overlap(pb, eb) or not ego.intersects(poly):
                    continue
                ang = _angle_to(s, (poly.centroid.x, poly.centroid.y))
                if ang < 30 or ((ar[t][0] or ar[t][1] or junction) and not ang > 150):
                    ttc = 0.0
                else:
                    skip.add(tok)
    progress = []
    for tr, mult in ((ref_traj, None), (traj, nc * dac)):
        if mult is None:
            if id(tr) not in _REF:
                rnc, rdac, _ = nc_dac(tr)
                _REF[id(tr)] = (tr, rnc * rdac)
            mult = _REF[id(tr)][1]
        a, b = corners(tr[0])[1], corners(tr[-1])[1]
        progress.append((max(line.project(Point(*b)) - line.project(Point(*a)), 0.0) * mult, mult))
    best = max(p for p, _ in progress)
    ep = progress[1][0] / best if best > 5.0 else (0.0 if progress[1][1] == 0 else 1.0)
    c = comfortable(traj)
    return {"NC": nc, "DAC": dac, "TTC": ttc, "EP": ep, "C": c,
            "PDMS": nc * dac * (5 * ttc + 5 * ep + 2 * c) / 12}


def savgol(y, window, order, deriv=0):
    """Savitzky-Golay value or derivative (per unit DT) at every sample, from polynomial fits."""
    n = len(y)
    window = min(window, n)
    half = window // 2
    t = np.arange(n) * DT
    out = np.zeros(n)
    for i in range(n):
        if i < half:
            lo, at = 0, t[i]
        elif i >= n - half:
            lo, at = n - window, t[i]
        else:
            lo = i - (window - 1) // 2
            at = t[lo] + (window - 1) / 2 * DT
        u = t[lo:lo + window] - at   # fit in time measured from the evaluation point
        coef = np.linalg.lstsq(np.vander(u, order + 1, increasing=True), y[lo:lo + window], rcond=None)[0]
        out[i] = coef[deriv] * math.factorial(deriv)
    return np.round(out, 8)


def comfortable(traj) -> float:
    acc = np.array([s["a"] for s in traj])
    head = np.unwrap([s["h"] for s in traj])
    n = len(traj)
    lon = savgol(acc, n, 2)
    ok = [(-4.05 < lon).all() and (lon < 2.40).all()]   # lateral acceleration: 0 in the bicycle model, within
    jerk = savgol(savgol(np.abs(acc), 8, 2), n, 2, 1)
    lon_jerk = savgol(savgol(acc, 8, 2), n, 2, 1)
    ok += [(np.abs(jerk) < 8.37).all(), (np.abs(lon_jerk) < 4.13).all(),
           (np.abs(savgol(head, 5, 3, 2)) < 1.93).all(), (np.abs(savgol(head, 5, 2, 1)) < 0.95).all()]
    return float(all(ok))
