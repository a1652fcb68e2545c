"""prt.kinds: one registered kind per representation, owning its shape rule, packing,
file members and shading; callers never branch on shapes."""

import numpy as np
import pytest

from prt.errors import PrtError
from prt.kinds import registry
from prt.kinds.base import TransferKind
from prt.shading.shade import prepare, shade


def test_built_in_kinds():
    sources = {"scalar", "channel", "glossy", "glossy_channel"}
    assert set(registry.names()) == sources | {"cpca_" + n for n in sources}
    s, c = registry.get("scalar"), registry.get("channel")
    assert s.plain_shape(10, 9) == (10, 9) and c.plain_shape(10, 9) == (10, 9, 3)
    assert s.members == c.members == ("coeffs",)
    assert registry.get("glossy").view_dependent and not s.view_dependent
    with pytest.raises(PrtError, match="unknown transfer kind 'hologram'.*scalar, channel"):
        registry.get("hologram")


@pytest.mark.parametrize(("shape", "name"), [((7, 9), "scalar"), ((7, 9, 3), "channel")])
def test_infer_is_the_one_shape_rule(shape, name):
    assert registry.infer(np.zeros(shape, np.float32)).name == name


@pytest.mark.parametrize("shape", [(7,), (7, 9, 2), (7, 9, 3, 1)])
def test_infer_refuses_what_no_kind_accepts(shape):
    with pytest.raises(PrtError, match="not of one known kind"):
        registry.infer(np.zeros(shape, np.float32))


@pytest.mark.parametrize("name", ["scalar", "channel"])
def test_members_round_trip_and_pack_unpack(name, rng):
    kind = registry.get(name)
    T = rng.standard_normal(kind.plain_shape(70, 4)).astype(np.float32)
    members = kind.to_members(T)
    np.testing.assert_array_equal(kind.from_members(members.__getitem__), T)
    data = kind.pack(T)
    assert not data.flags.writeable
    np.testing.assert_array_equal(kind.unpack(data, 70, 4), T)
    with pytest.raises(PrtError, match=f"{name} transfer must have shape"):
        kind.check(np.zeros((70, 4, 2), np.float32))


def test_a_new_kind_enters_through_the_registry(rng):
    """A representation registered from outside is shaded through the same public API,
    with no change to shading (the extension point the glossy and compressed kinds use)."""

    class Halved(TransferKind):
        name, shape_rule, members = "test-halved", "(V, C, 2)", ("coeffs",)

        def matches(self, shape):
            return len(shape) == 3 and shape[2] == 2

        def plain_shape(self, V, C):
            return (V, C, 2)

        def check(self, coeffs):
            return coeffs.shape[0], coeffs.shape[1]

        def pack(self, coeffs):
            return coeffs.sum(axis=2)  # the two halves are added once, at load

        def shade(self, data, V, light, albedo, out, packed, view=None):
            T = data if packed else data.sum(axis=2)
            out[:] = albedo / np.pi * (T.astype(np.float64) @ light)
            return 0

    kind = registry.register(Halved())
    try:
        T = rng.random((5, 4, 2)).astype(np.float32)
        L = rng.random((4, 3))
        want = 0.5 / np.pi * (T.sum(axis=2).astype(np.float64) @ L)
        np.testing.assert_allclose(shade(T, L, np.full(3, 0.5)), want, rtol=1e-6)
        p = prepare(T)
        assert p.kind is kind and p.shape == (5, 4, 2)
        np.testing.assert_allclose(shade(p, L, np.full(3, 0.5)), want, rtol=1e-6)
        with pytest.raises(AssertionError, match="registered twice"):
            registry.register(Halved())
    finally:
        registry._KINDS.pop("test-halved")


class _Facing(TransferKind):
    """A view-dependent toy kind: (V, C) transfer dimmed by the view's cosine to +Y."""

    name, shape_rule, members, view_dependent = "test-facing", "(V, C, 1)", ("coeffs",), True

    def matches(self, shape):
        return len(shape) == 3 and shape[2] == 1

    def plain_shape(self, V, C):
        return (V, C, 1)

    def check(self, coeffs):
        return coeffs.shape[0], coeffs.shape[1]

    def pack(self, coeffs):
        return coeffs[..., 0].copy()

    def shade(self, data, V, light, albedo, out, packed, view=None):
        T = data if packed else data[..., 0]
        out[:] = (albedo / np.pi * (T.astype(np.float64) @ light)) * view[:, 1:2]
        self.seen = view
        return 0


def test_a_view_dependent_kind_gets_the_view_and_the_renderer_supplies_it(rng):
    from prt.geometry.camera import Camera
    from prt.render.renderer import Renderer

    kind = registry.register(_Facing())
    try:
        P = np.array([[-1.0, 0, -1], [1, 0, -1], [0, 0, 1]])
        F = np.array([[0, 2, 1]])
        T = rng.random((3, 1, 1)).astype(np.float32)
        L = np.ones((1, 3))
        with pytest.raises(PrtError, match="view-dependent: give the view"):
            shade(T, L, np.ones(3))
        view = np.tile([0.0, 0.6, 0.8], (3, 1))
        np.testing.assert_allclose(shade(T, L, np.ones(3), view=view)[:, 0],
                                   T[:, 0, 0] / np.pi * 0.6, rtol=1e-6)
        with pytest.raises(PrtError, match="unit vectors"):
            shade(T, L, np.ones(3), view=2 * view)
        with pytest.raises(PrtError, match="view-independent"):
            shade(T[..., 0], L, np.ones(3), view=view)
        cam = Camera(origin=(0.0, 3.0, 0.5), target=(0.0, 0.0, 0.0), vfov=60.0, width=8,
                     height=8)
        r = Renderer(cam, P, F, T, np.ones(3), spp=1)
        assert r.transfer.kind is kind
        r.frame(L)
        eye = np.array(cam.origin) - P
        np.testing.assert_allclose(kind.seen, eye / np.linalg.norm(eye, axis=1)[:, None],
                                   rtol=1e-12)
    finally:
        registry._KINDS.pop("test-facing")


def test_features_are_the_plain_form_over_the_largest_dc_term(rng):
    """The refinement measure's input (prt.transfer.refine): |f_a - f_b| is the change of
    transfer relative to the brightest vertex's DC response, for the built-in kinds and,
    by the default, for any kind whose plain form starts with its DC term."""
    T = rng.standard_normal((6, 9)).astype(np.float32)
    T[2, 0] = -5.0  # the largest |DC|
    f = registry.get("scalar").features(T)
    np.testing.assert_allclose(f, T.astype(np.float64) / 5.0)
    C3 = rng.standard_normal((6, 9, 3)).astype(np.float32)
    C3[4, 0, 2] = 7.0
    g = registry.get("channel").features(C3)
    assert g.shape == (6, 27)
    np.testing.assert_allclose(g, C3.reshape(6, 27).astype(np.float64) / 7.0)
    assert np.abs(g).max() >= 1.0  # not divided by each vertex's own DC

    class Matrix(TransferKind):  # a (V, C, C) kind using the default
        pass

    M = rng.standard_normal((5, 4, 4))
    M[1, 0, 0] = 3.0
    M[:, 0, 0] = np.clip(M[:, 0, 0], -3.0, 3.0)
    np.testing.assert_allclose(Matrix().features(M), M.reshape(5, 16) / 3.0)
    zero = registry.get("scalar").features(np.zeros((3, 4), np.float32))
    assert np.all(zero == 0.0)  # no division by zero for a black mesh
