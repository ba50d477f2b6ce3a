"""A slow, literal reference implementation of the paper's §4 for testing the compiled kernel.

Written independently of ``jnd/kernel.py`` and ``jnd/topology.py``: it finds the affected face
pairs from a plain edge -> faces dictionary, moves the vertex with the paper's Eq. (9) written out,
computes the initial contrast with Eq. (3) in spherical coordinates, re-derives CSF, masking and the
psychometric function from the paper's formulas, and searches each light separately with
Algorithm 1 verbatim.  Only the camera projection (``jnd.display``, tested on its own) is shared.
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np


def csf(f, a, f0, p):  # Eq. (6)
    return (1 - a + f / f0) * math.exp(-(f**p))


def masking(c, k1, k2, s, b):  # Eq. (7)
    return (1 + (k1 * (k2 * c) ** s) ** b) ** (1 / b)


def eq3_contrast(n1, n2, light):
    """Eq. (3) via the spherical coordinates of the light in the (n1-n2, n1+n2, cross) frame."""
    z = (n1 + n2) / np.linalg.norm(n1 + n2)
    dn = np.linalg.norm(n1 - n2)
    if dn == 0:
        return 0.0
    x = (n1 - n2) / dn
    y = np.cross(z, x)
    theta = math.acos(max(-1.0, min(1.0, float(light @ z))))
    alpha = math.atan2(float(light @ y), float(light @ x))
    phi = math.acos(max(-1.0, min(1.0, float(n1 @ n2))))
    return abs(math.cos(alpha) * math.tan(theta) * math.tan(phi / 2))


def eq2_contrast(n1, n2, light):
    l1, l2 = max(float(light @ n1), 0.0), max(float(light @ n2), 0.0)
    return 0.0 if l1 + l2 == 0 else abs(l1 - l2) / (l1 + l2)


class Reference:
    def __init__(self, positions, faces, camera, display, model):
        self.pos = np.asarray(positions, float)
        self.faces = [tuple(int(i) for i in f) for f in faces]
        self.camera = camera
        self.display = display
        self.params = model.as_tuple()
        self.edge_faces = defaultdict(list)
        for fi, f in enumerate(self.faces):
            for k in range(3):
                self.edge_faces[frozenset((f[k], f[(k + 1) % 3]))].append(fi)

    def normal(self, fi, pos):
        p, q, r = (pos[i] for i in self.faces[fi])
        n = np.cross(q - p, r - p)
        return n / np.linalg.norm(n)

    def moved_normal(self, fi, v, direction, d):
        """Eq. (9): (v1 - v2) x (v3 - v2) + d (dir x (v3 - v2)) with the face written (v2, v1, v3)."""
        f = self.faces[fi]
        k = f.index(v)
        v1, v3, v2 = f[k], f[(k + 1) % 3], f[(k + 2) % 3]  # cyclic (v1, v3, v2) == (v2, v1, v3)
        p1, p2, p3 = self.pos[v1], self.pos[v2], self.pos[v3]
        n = np.cross(p1 - p2, p3 - p2) + d * np.cross(direction, p3 - p2)
        return n / np.linalg.norm(n)

    def affected_pairs(self, v):
        """Pairs (f1, f2, shared edge) with at least one face containing v; f1 contains v."""
        pairs = []
        ring = [fi for fi, f in enumerate(self.faces) if v in f]
        seen = set()
        for fi in ring:
            f = self.faces[fi]
            for k in range(3):
                e = frozenset((f[k], f[(k + 1) % 3]))
                fs = self.edge_faces[e]
                if len(fs) != 2 or e in seen:
                    continue
                seen.add(e)
                f1, f2 = fs if v in self.faces[fs[0]] else fs[::-1]
                pairs.append((f1, f2, tuple(e)))
        return pairs

    def opposite(self, fi, edge):
        return next(i for i in self.faces[fi] if i not in edge)

    def visibility(self, v, direction, d, light):
        a, f0, p, k1, k2, s, b, beta = self.params
        direction = np.asarray(direction, float)
        moved = self.pos.copy()
        moved[v] = self.pos[v] + d * direction
        best = 0.0
        for f1, f2, edge in self.affected_pairs(v):
            n1, n2 = self.normal(f1, self.pos), self.normal(f2, self.pos)
            if light @ n1 <= 0 or light @ n2 <= 0:
                continue  # the pair counts only where both faces are lit before the displacement
            c = eq3_contrast(n1, n2, light)
            n1m = self.moved_normal(f1, v, direction, d)
            n2m = self.moved_normal(f2, v, direction, d) if v in self.faces[f2] else n2
            c_new = eq2_contrast(n1m, n2m, light)
            v3 = edge[0]
            v4 = self.opposite(f2, edge)
            before = np.sign(n1 @ (self.pos[v4] - self.pos[v3]))
            after = np.sign(n1m @ (moved[v4] - moved[v3]))
            delta_c = c_new + c if before * after < 0 else abs(c_new - c)  # Eq. (12)
            o1, o2 = self.opposite(f1, edge), v4
            f_old = float(self.display.cycles_per_degree(self.camera.length_px(self.pos[o1], self.pos[o2])))
            f_new = float(self.display.cycles_per_degree(self.camera.length_px(moved[o1], moved[o2])))
            sens = max(csf(f_old, a, f0, p), csf(f_new, a, f0, p))
            t = masking(c * sens, k1, k2, s, b) / sens  # Eq. (8)
            prob = 1 - math.exp(-((delta_c / t) ** beta))  # Eq. (11)
            best = max(best, prob)
        return best

    def threshold(self, v, direction, light, *, th=0.95, precision=0.005, upper):
        """Algorithm 1 verbatim, for one light; returns (dist, visibility)."""
        lo, hi = 0.0, upper
        dist = hi
        vis = self.visibility(v, direction, dist, light)
        if vis < th - precision:
            return dist, vis
        for _ in range(200):
            if abs(vis - th) <= precision:
                break
            dist = (hi - lo) / 2 + lo
            vis = self.visibility(v, direction, dist, light)
            if vis > th:
                hi = dist
            else:
                lo = dist
        return dist, vis
