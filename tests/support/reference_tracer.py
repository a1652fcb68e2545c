"""An independent Monte Carlo path tracer, used only as a test oracle.

It shares no code with prt's precompute: embreex is called directly, directions are
drawn by plain cosine-weighted sampling with numpy's generator, lighting is any
callable L(dirs) -> (N, 3), and interreflection is a random walk (no SH anywhere).
It estimates the outgoing radiance of diffuse query points,

    L_o(p) = (rho(p) / pi) * int L_in(p, w) max(n . w, 0) dw,

with L_in the environment where a ray escapes and, for up to ``bounces`` further
bounces, the outgoing radiance of the diffuse surface it hits (geometric normal facing
the ray; albedo of the face). When the lighting is band-limited to the SH order used by
prt, PRT is exact up to its own sampling and tessellation error, so the two agree.
"""

import math

import numpy as np
from embreex import rtcore_scene as rtcs
from embreex.mesh_construction import TriangleMesh


class ReferenceTracer:
    """Path tracer over a triangle soup with per-face albedo (F, 3) and an optional
    per-face double-sided flag (F,) (default: all single-sided)."""

    def __init__(self, vertices, faces, face_albedo, double_sided=None):
        self.v = np.asarray(vertices, dtype=np.float64)
        self.f = np.asarray(faces, dtype=np.int64)
        self.albedo = np.asarray(face_albedo, dtype=np.float64).reshape(-1, 3)
        self.two_sided = (np.zeros(len(self.f), bool) if double_sided is None
                          else np.asarray(double_sided, bool))
        tri = self.v[self.f]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        self.ng = n / np.linalg.norm(n, axis=1, keepdims=True)
        self.scene = rtcs.EmbreeScene()
        TriangleMesh(self.scene, tri.astype(np.float32))
        lo, hi = self.v.min(axis=0), self.v.max(axis=0)
        self.eps = 1e-6 * float(np.linalg.norm(hi - lo))

    @staticmethod
    def _cosine_dirs(rng, normals):
        """Cosine-weighted directions about each normal (N, 3) (Malley's method)."""
        n = normals.shape[0]
        u1, u2 = rng.random(n), rng.random(n)
        r, phi = np.sqrt(u1), 2 * math.pi * u2
        local = np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1 - u1)], axis=1)
        # orthonormal frame (Duff et al. 2017)
        z = normals
        sign = np.where(z[:, 2] >= 0, 1.0, -1.0)
        a = -1.0 / (sign + z[:, 2])
        b = z[:, 0] * z[:, 1] * a
        t = np.stack([1 + sign * z[:, 0] ** 2 * a, sign * b, -sign * z[:, 0]], axis=1)
        s = np.stack([b, sign + z[:, 1] ** 2 * a, -z[:, 1]], axis=1)
        return local[:, :1] * t + local[:, 1:2] * s + local[:, 2:] * z

    def radiance(self, points, normals, albedo, env, samples, bounces, seed=0):
        """Outgoing radiance (P, 3) at diffuse points with the given normals and albedo.

        ``bounces = 0`` is direct lighting with shadows; each further bounce adds one
        more diffuse reflection. ``env(dirs (N,3)) -> (N,3)`` radiance of the
        environment. The standard error of each estimate falls like 1/sqrt(samples).
        """
        rng = np.random.default_rng(seed)
        P = points.shape[0]
        nrm = np.repeat(np.asarray(normals, np.float64), samples, axis=0)
        org = np.repeat(np.asarray(points, np.float64), samples, axis=0) + self.eps * nrm
        thr = np.ones((P * samples, 3))
        total = np.zeros((P * samples, 3))
        alive = np.arange(P * samples)
        for depth in range(bounces + 1):
            d = self._cosine_dirs(rng, nrm)
            hit = self.scene.run(org.astype(np.float32), d.astype(np.float32), output=1)
            prim = hit["primID"]
            miss = prim < 0
            total[alive[miss]] += thr[miss] * env(d[miss])
            keep = ~miss
            if depth == bounces or not np.any(keep):
                break
            prim = prim[keep]
            t = hit["tfar"][keep].astype(np.float64)
            p = org[keep] + t[:, None] * d[keep]
            ng = self.ng[prim]
            back = np.sum(ng * d[keep], axis=1) > 0
            ng = np.where(back[:, None], -ng, ng)  # face the ray
            # cosine sampling: (rho/pi) * pi * L_in  -> the throughput picks up rho;
            # the back of a single-sided face is black
            reflect = ~back | self.two_sided[prim]
            thr = thr[keep] * self.albedo[prim] * reflect[:, None]
            alive = alive[keep]
            nrm = ng
            org = p + self.eps * ng
        E = total.reshape(P, samples, 3).mean(axis=1)  # (1/pi) int L_in cos, as a mean
        return np.asarray(albedo, np.float64).reshape(-1, 3) * E
