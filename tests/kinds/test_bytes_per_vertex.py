"""A kind declares its memory per vertex (for the estimates of :mod:`prt.memory`): the
plain shape's size by default, and what a kind overrides enters every estimate."""

from prt.kinds import registry
from prt.kinds.vector import VectorKind
from prt.render import tiles
from prt.settings import TransferSettings
from prt.transfer import footprint


def test_the_default_is_the_plain_shape():
    assert registry.get("scalar").bytes_per_vertex(25) == 100
    assert registry.get("channel").bytes_per_vertex(25) == 300
    assert registry.get("channel").bytes_per_vertex(25, itemsize=2) == 150


def test_an_overriding_kind_enters_the_estimates(monkeypatch):
    class Fat(VectorKind):
        def bytes_per_vertex(self, n_coeffs, itemsize=4):
            return 1000 * n_coeffs

    fat = Fat("scalar", 1)
    st = TransferSettings(order=3, mode="shadowed", samples=16)
    base = footprint.precompute_bytes(10_000, 20_000, st)
    render = tiles.render_bytes(64, 64, 4, 10_000, 9, "scalar")
    monkeypatch.setitem(registry._KINDS, "scalar", fat)
    assert footprint.precompute_bytes(10_000, 20_000, st) - base == 2 * 10_000 * (9000 - 36)
    assert tiles.render_bytes(64, 64, 4, 10_000, 9, "scalar") - render == 2 * 10_000 * (
        9000 - 36)
