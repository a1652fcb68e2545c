"""An independent Monte Carlo path tracer, used only as a test oracle.

It shares no code with prt: embreex is called directly, directions are drawn with
numpy's generator, lighting is any callable L(dirs) -> (N, 3), interreflection is a
random walk, and the only spherical harmonics are those of ``support.sh_oracle`` (an
independent formula), used for the band-limited glossy quantity below.

Diffuse (``radiance``): the outgoing radiance of diffuse query points,

    L_o(p) = (rho(p) / pi) * int L_in(p, w) max(n . w, 0) dw,

with L_in the environment where a ray escapes and, for up to ``bounces`` further
bounces, the outgoing radiance of the diffuse surface it hits (geometric normal facing
the ray; albedo of the face). When the lighting is band-limited to the SH order used by
prt, PRT is exact up to its own sampling and tessellation error, so the two agree.

Glossy (``glossy_radiance``): for the Phong BRDF

    f(wi, wo) = rho_d / pi + rho_s (e + 2) / (2 pi) max(0, r . wi)^e,  r = 2 (n . wo) n - wo,

the band-limited quantity glossy PRT computes at order N,

    L_o(p, wo) = int_sphere L_in(p, w) H_N(w) dw,   H_N = P_N[f(., wo) max(0, n . w)],

P_N the projection onto the first N^2 real SH (e = 0 is the limit e -> 0+: the lobe
is the indicator of r . wi > 0, not numpy's 0 ** 0 = 1 everywhere). Below the tangent
plane (n . w <= 0) L_in is the environment, unoccluded (PRT's convention: the cosine,
not visibility, handles the horizon, and H_N rings there); above it, the environment
where the ray escapes and, where it hits, 0 (shadowed) or the diffuse outgoing radiance
of the hit (interreflected). The face albedo of a glossy face is its diffuse albedo:
glossy surfaces reflect into the scene only their diffuse part. ``lobe_coefficients``
projects the lobe by its own quadrature; ``glossy_kernel`` gives H_N's world-frame
coefficients, hence the exact unshadowed answer sum_i H_i L_i for SH lighting L_i.
"""

import math
from functools import lru_cache

import numpy as np
from embreex import rtcore_scene as rtcs
from embreex.mesh_construction import TriangleMesh

from support.sh_oracle import real_sh
from support.sphere import gauss_sphere


def _frame(z):
    """Two unit tangents (N, 3) completing each unit normal z (N, 3) (Duff et al. 2017)."""
    sign = np.where(z[:, 2] >= 0, 1.0, -1.0)
    a = -1.0 / (sign + z[:, 2])
    b = z[:, 0] * z[:, 1] * a
    t = np.stack([1 + sign * z[:, 0] ** 2 * a, sign * b, -sign * z[:, 0]], axis=1)
    s = np.stack([b, sign + z[:, 1] ** 2 * a, -z[:, 1]], axis=1)
    return t, s


def _quad_nodes(exponent, order):
    """Gauss-Legendre nodes per axis of the lobe quadrature: enough to resolve a lobe of
    angular width ~1/sqrt(e) over 2 pi, and the basis up to band order - 1."""
    return int(min(400, 48 + 8 * math.sqrt(exponent) + 2 * order))


@lru_cache(maxsize=4096)
def lobe_coefficients(order, exponent, cos_view):
    """SH coefficients (N^2,) of P_N[(e + 2) / (2 pi) max(0, r . w)^e max(0, w_z)] in
    the local frame where the normal is +z and the view wo = (sin t, 0, cos t) with
    cos t = ``cos_view`` (so r = (-sin t, 0, cos t)).

    Own quadrature, exact at the kinks: only the hemisphere w_z > 0 is integrated
    (Gauss-Legendre in mu = w_z), split at mu = sin t where the circle of constant mu
    starts to leave the half-space r . w > 0, and for each mu Gauss-Legendre in phi over
    exactly the arc where r . w > 0. The integrand is even in phi (mirror y -> -y), so
    the m < 0 (sin) coefficients are 0 and only the half arc phi in (phi0, pi) is
    integrated, doubled. With e = 0 and cos_view = 1 this is the clamped cosine over
    pi, i.e. the diffuse kernel.
    """
    e = float(exponent)
    cos_t = float(cos_view)
    sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
    x, w = np.polynomial.legendre.leggauss(_quad_nodes(e, order))
    coeffs = np.zeros(order * order)
    for lo, hi in ((0.0, sin_t), (sin_t, 1.0)):
        if hi <= lo:
            continue
        mu = lo + (hi - lo) * (x + 1) / 2
        w_mu = (hi - lo) / 2 * w
        s = np.sqrt(np.maximum(0.0, 1.0 - mu * mu))
        a, b = sin_t * s, cos_t * mu  # r . w = b - a cos(phi)
        with np.errstate(divide="ignore", invalid="ignore"):
            c = np.where(a > 0, b / np.where(a > 0, a, 1.0), np.where(b >= 0, np.inf, -np.inf))
        phi0 = np.arccos(np.clip(c, -1.0, 1.0))  # r . w > 0 on (phi0, 2 pi - phi0)
        span = math.pi - phi0  # the half arc (phi0, pi), weighted twice
        phi = phi0[:, None] + span[:, None] * (x[None, :] + 1) / 2
        wt = w_mu[:, None] * span[:, None] * w[None, :]
        d = np.stack([s[:, None] * np.cos(phi), s[:, None] * np.sin(phi),
                      np.broadcast_to(mu[:, None], phi.shape)], axis=-1).reshape(-1, 3)
        rw = np.maximum(0.0, (b[:, None] - a[:, None] * np.cos(phi))).ravel()
        g = (e + 2) / (2 * math.pi) * rw ** e * d[:, 2] * wt.ravel()
        for l in range(order):
            for m in range(l + 1):
                coeffs[l * (l + 1) + m] += g @ real_sh(l, m, d)
    coeffs.setflags(write=False)
    return coeffs


def _glossy_setup(normals, view, diffuse, specular, exponent, order):
    """Validated inputs of a glossy query and each point's local frame and lobe.

    Returns the normals n, tangents tx (toward the view) and ty = n x tx (P, 3 each),
    rho_d and rho_s (P, 3), the diffuse kernel's coefficients (N^2,) and each point's
    lobe coefficients (P, N^2), all in the local frame (tx, ty, n).
    """
    n = np.asarray(normals, np.float64)
    if n.ndim != 2 or n.shape[1] != 3:
        raise ValueError(f"normals must be (P, 3), got {n.shape}")
    P = n.shape[0]
    wo = np.broadcast_to(np.asarray(view, np.float64), (P, 3))
    rho_d = np.broadcast_to(np.asarray(diffuse, np.float64), (P, 3))
    rho_s = np.broadcast_to(np.asarray(specular, np.float64), (P, 3))
    e = np.broadcast_to(np.asarray(exponent, np.float64), (P,))
    for name, a in (("normals", n), ("view", wo), ("diffuse", rho_d), ("specular", rho_s),
                    ("exponent", e)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} has NaN or Inf")
    if np.any(e < 0):
        raise ValueError("exponent must be >= 0")
    if int(order) != order or order < 1:
        raise ValueError(f"order must be an integer >= 1, got {order}")
    ln, lw = np.linalg.norm(n, axis=1), np.linalg.norm(wo, axis=1)
    if np.any(ln == 0) or np.any(lw == 0):
        raise ValueError("normals and view directions must be nonzero")
    n, wo = n / ln[:, None], wo / lw[:, None]
    cos_o = np.clip(np.sum(n * wo, axis=1), -1.0, 1.0)
    tang = wo - cos_o[:, None] * n
    lt = np.linalg.norm(tang, axis=1)
    t0, _ = _frame(n)
    tx = np.where(lt[:, None] > 1e-12, tang / np.where(lt > 1e-12, lt, 1.0)[:, None], t0)
    ty = np.cross(n, tx)
    cd = lobe_coefficients(int(order), 0.0, 1.0)
    cs = np.stack([lobe_coefficients(int(order), float(e[i]), float(cos_o[i]))
                   for i in range(P)]) if P else np.zeros((0, order * order))
    return n, tx, ty, rho_d, rho_s, cd, cs


def _kernel_at(cd, cs, index, local):
    """H_N's diffuse and lobe parts at local directions (M, 3), point ``index`` (M,)."""
    order = math.isqrt(cd.shape[0])
    hd, hs = np.zeros(len(local)), np.zeros(len(local))
    for l in range(order):
        for m in range(-l, l + 1):
            y = real_sh(l, m, local)
            hd += cd[l * (l + 1) + m] * y
            hs += cs[index, l * (l + 1) + m] * y
    return hd, hs


def glossy_kernel(normals, view, diffuse, specular, exponent, order):
    """World-frame SH coefficients (P, N^2, 3) of H_N = P_N[f(., wo) max(0, n . w)].

    ``normals`` (P, 3), ``view`` (P, 3) or (3,) toward the viewer (normalised here),
    ``diffuse``, ``specular`` (P, 3) or (3,), ``exponent`` scalar or (P,). For lighting
    with coefficients L_i (order N, L_i = int L y_i dw) the unshadowed band-limited
    glossy radiance is sum_i H_i L_i, exactly ``int L f max(0, n . w) dw`` when the
    lighting is band-limited to order N. Computed from the local-frame coefficients of
    ``lobe_coefficients`` by an exact product quadrature of H_N y_j in world axes.
    """
    n, tx, ty, rho_d, rho_s, cd, cs = _glossy_setup(normals, view, diffuse, specular,
                                                    exponent, order)
    d, w = gauss_sphere(order + 1, 2 * order + 1)  # exact for the degree 2N-2 products
    Yw = np.stack([real_sh(l, m, d) for l in range(order) for m in range(-l, l + 1)], axis=1)
    out = np.zeros((n.shape[0], order * order, 3))
    for p in range(n.shape[0]):
        local = np.stack([d @ tx[p], d @ ty[p], d @ n[p]], axis=1)
        hd, hs = _kernel_at(cd, cs, np.full(len(d), p), local)
        out[p] = (Yw.T @ (w * hd))[:, None] * rho_d[p] + (Yw.T @ (w * hs))[:, None] * rho_s[p]
    return out


class ReferenceTracer:
    """Path tracer over a triangle soup with per-face albedo (F, 3) and an optional
    per-face double-sided flag (F,) (default: all single-sided). For glossy faces give
    their diffuse albedo: that is all they reflect into the scene."""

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
        t, s = _frame(normals)
        return local[:, :1] * t + local[:, 1:2] * s + local[:, 2:] * normals

    def _hit(self, org, d):
        """Embree primitive ids (N,) (-1: escaped) and distances (N,)."""
        hit = self.scene.run(org.astype(np.float32), d.astype(np.float32), output=1)
        return hit["primID"], hit["tfar"].astype(np.float64)

    def _bounce(self, org, d, prim, t):
        """Hit points (K, 3), normals facing the ray (K, 3) and reflectance (K, 3) (the
        face albedo; 0 on the back of a single-sided face) of rays that hit (prim >= 0)."""
        p = org + t[:, None] * d
        ng = self.ng[prim]
        back = np.sum(ng * d, axis=1) > 0
        ng = np.where(back[:, None], -ng, ng)  # face the ray
        reflect = ~back | self.two_sided[prim]
        return p, ng, self.albedo[prim] * reflect[:, None]

    def _walk(self, rng, points, normals, env, samples, bounces):
        """Per-sample estimates (P, samples, 3) of (1/pi) int L_in max(n . w, 0) dw."""
        P = points.shape[0]
        nrm = np.repeat(np.asarray(normals, np.float64), samples, axis=0)
        org = np.repeat(np.asarray(points, np.float64), samples, axis=0) + self.eps * nrm
        thr = np.ones((P * samples, 3))
        total = np.zeros((P * samples, 3))
        alive = np.arange(P * samples)
        for depth in range(bounces + 1):
            d = self._cosine_dirs(rng, nrm)
            prim, t = self._hit(org, d)
            miss = prim < 0
            total[alive[miss]] += thr[miss] * env(d[miss])
            keep = ~miss
            if depth == bounces or not np.any(keep):
                break
            # cosine sampling: (rho/pi) * pi * L_in  -> the throughput picks up rho;
            # the back of a single-sided face is black
            p, ng, rho = self._bounce(org[keep], d[keep], prim[keep], t[keep])
            thr = thr[keep] * rho
            alive = alive[keep]
            nrm = ng
            org = p + self.eps * ng
        return total.reshape(P, samples, 3)

    def radiance(self, points, normals, albedo, env, samples, bounces, seed=0,
                 with_error=False):
        """Outgoing radiance (P, 3) at diffuse points with the given normals and albedo.

        ``bounces = 0`` is direct lighting with shadows; each further bounce adds one
        more diffuse reflection. ``env(dirs (N,3)) -> (N,3)`` radiance of the
        environment. The standard error of each estimate falls like 1/sqrt(samples);
        ``with_error=True`` returns it too, as ``(radiance, standard_error)``, both
        (P, 3) (the sample standard deviation over sqrt(samples)).
        """
        rng = np.random.default_rng(seed)
        E = self._walk(rng, points, normals, env, samples, bounces)
        rho = np.asarray(albedo, np.float64).reshape(-1, 3)
        L = rho * E.mean(axis=1)  # (1/pi) int L_in cos, as a mean
        if not with_error:
            return L
        return L, rho * E.std(axis=1, ddof=1) / math.sqrt(samples)

    def ring_radiance(self, vertices, normals, albedo, env, samples, bounces, radius=0.02,
                      seed=0, with_error=False):
        """Outgoing radiance (P, 3) of the *surface around* mesh vertices: the mean over
        a small circle on the surface about each vertex, the limit a per-pixel renderer
        reaches at the vertex (prt's ``vertex_transfer = "face_limit"``).

        ``vertices`` (P,) indices into this tracer's vertices; ``normals`` (V, 3) the
        mesh's vertex normals, interpolated barycentrically at each point (renormalised);
        ``albedo`` (P, 3). Every sample draws its own point: an angle uniform over the
        vertex's full angle around it (the corner angles of the faces that use the
        vertex index, so a crease-split vertex keeps to its own faces), the point at
        distance ``radius`` times the vertex's shortest edge inside the face the angle
        falls in; then one cosine-sampled walk from it, as :meth:`radiance`. The radius
        must be large against the ray offset (``self.eps``) so that a ray leaving the
        point below its own face's plane does hit that face.
        """
        rng = np.random.default_rng(seed)
        idx = np.asarray(vertices, np.int64)
        nrm_v = np.asarray(normals, np.float64)
        pts = np.empty((idx.size * samples, 3))
        nrm = np.empty((idx.size * samples, 3))
        for i, vtx in enumerate(idx):
            pts[i * samples:(i + 1) * samples], nrm[i * samples:(i + 1) * samples] = \
                self._ring_points(rng, vtx, nrm_v, samples, radius)
        E = self._walk(rng, pts, nrm, env, 1, bounces).reshape(idx.size, samples, 3)
        rho = np.asarray(albedo, np.float64).reshape(-1, 3)
        L = rho * E.mean(axis=1)
        if not with_error:
            return L
        return L, rho * E.std(axis=1, ddof=1) / math.sqrt(samples)

    def _ring_points(self, rng, vtx, normals, samples, radius):
        """``samples`` random points (and interpolated unit normals) on the circle of
        :meth:`ring_radiance` about vertex index ``vtx``."""
        rows, cols = np.nonzero(self.f == vtx)
        if rows.size == 0:
            raise ValueError(f"vertex {vtx} is used by no face")
        p = self.v[vtx]
        b = self.v[self.f[rows, (cols + 1) % 3]]
        c = self.v[self.f[rows, (cols + 2) % 3]]
        ib, ic = self.f[rows, (cols + 1) % 3], self.f[rows, (cols + 2) % 3]
        eb, ec = b - p, c - p
        lb, lc = np.linalg.norm(eb, axis=1), np.linalg.norm(ec, axis=1)
        corner = np.arccos(np.clip(np.sum(eb * ec, axis=1) / (lb * lc), -1.0, 1.0))
        r = radius * min(lb.min(), lc.min())
        theta = rng.random(samples) * corner.sum()
        k = np.minimum(np.searchsorted(np.cumsum(corner), theta, side="right"), rows.size - 1)
        phi = theta - np.concatenate([[0.0], np.cumsum(corner)])[k]  # angle from edge p->b
        ua = eb[k] / lb[k, None]
        along = np.sum(ec[k] * ua, axis=1)
        perp = ec[k] - along[:, None] * ua
        h = np.linalg.norm(perp, axis=1)
        t = r * np.sin(phi) / h  # barycentric weight of c
        s = (r * np.cos(phi) - t * along) / lb[k]  # of b
        q = p + s[:, None] * eb[k] + t[:, None] * ec[k]
        n = ((1 - s - t)[:, None] * normals[vtx] + s[:, None] * normals[ib[k]]
             + t[:, None] * normals[ic[k]])
        return q, n / np.linalg.norm(n, axis=1, keepdims=True)

    def glossy_radiance(self, points, normals, view, diffuse, specular, exponent, env, order,
                        samples, bounces=None, seed=0):
        """Band-limited glossy outgoing radiance and its standard error, both (P, 3).

        Estimates ``int_sphere L_in(p, w) H_N(w) dw`` (module docstring) at points (P, 3)
        with shading normals (P, 3), toward ``view`` (P, 3) or (3,): the unit direction
        from each point to the viewer (wo; normalised here). ``diffuse``, ``specular``
        (P, 3) or (3,) and ``exponent`` (scalar or (P,)) are the Phong parameters, ``env``
        the environment callable, ``order`` N the SH order of the projection.

        ``bounces``: None or 0 is shadowed (a blocked direction above the tangent plane
        brings 0); k >= 1 is interreflected: a blocked direction brings the diffuse
        outgoing radiance of the hit surface, estimated by the random walk of
        ``radiance`` with k - 1 further bounces, so k counts the diffuse reflections on
        the way from the environment to the glossy point (as ``bounces`` does for
        ``radiance``). Hits on the back of a single-sided face bring 0.

        Sampling: ``samples`` directions per point, stratified: ceil(samples / 2)
        uniform on the upper hemisphere about n (traced), the rest uniform on the lower
        one (environment only), each with pdf 1 / (2 pi). The standard error is
        sqrt(sum over the two strata of (sample variance / count)), per channel.
        H_N(w) is evaluated from ``lobe_coefficients`` in each point's local frame
        (n = +z, wo in the xz half-plane x > 0), since projection commutes with rotation.
        Deterministic for a seed.
        """
        if bounces is not None and (int(bounces) != bounces or bounces < 0):
            raise ValueError(f"bounces must be None or an integer >= 0, got {bounces}")
        if int(samples) != samples or samples < 4:
            raise ValueError(f"samples must be an integer >= 4, got {samples}")
        pts = np.asarray(points, np.float64)
        n, tx, ty, rho_d, rho_s, cd, cs = _glossy_setup(normals, view, diffuse, specular,
                                                        exponent, order)
        if pts.shape != n.shape:
            raise ValueError(f"points {pts.shape} and normals {n.shape} differ in shape")
        P, bounces = n.shape[0], int(bounces or 0)
        rng = np.random.default_rng(seed)
        mean, var = np.zeros((P, 3)), np.zeros((P, 3))
        upper = (int(samples) + 1) // 2
        for count, sign in ((upper, 1.0), (int(samples) - upper, -1.0)):
            idx = np.repeat(np.arange(P), count)
            mu = sign * rng.random(P * count)
            phi = 2 * math.pi * rng.random(P * count)
            s = np.sqrt(np.maximum(0.0, 1.0 - mu * mu))
            local = np.stack([s * np.cos(phi), s * np.sin(phi), mu], axis=1)
            d = local[:, :1] * tx[idx] + local[:, 1:2] * ty[idx] + mu[:, None] * n[idx]
            if sign < 0:
                L_in = env(d)
            else:
                org = pts[idx] + self.eps * n[idx]
                prim, t = self._hit(org, d)
                miss = prim < 0
                L_in = np.zeros((P * count, 3))
                L_in[miss] = env(d[miss])
                hit = ~miss
                if bounces and np.any(hit):
                    p, ng, rho = self._bounce(org[hit], d[hit], prim[hit], t[hit])
                    L_in[hit] = rho * self._walk(rng, p, ng, env, 1, bounces - 1)[:, 0]
            hd, hs = _kernel_at(cd, cs, idx, local)
            H = rho_d[idx] * hd[:, None] + rho_s[idx] * hs[:, None]
            v = (2 * math.pi * np.asarray(L_in, np.float64) * H).reshape(P, count, 3)
            mean += v.mean(axis=1)
            var += v.var(axis=1, ddof=1) / count
        return mean, np.sqrt(var)
