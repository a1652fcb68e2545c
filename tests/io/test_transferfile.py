"""prt.io.transferfile: round trip, byte reproducibility, atomic write, and refusals that
say which of format version, convention or scene hash differs."""

import zipfile

import numpy as np
import pytest

import prt
from prt.errors import PrtError
from prt.geometry.twins import TwinLayer
from prt.io import transferfile


def sample(mode="interreflected", order=3, V=10, F=6, **extra):
    rng = np.random.default_rng(3)
    C = order * order
    shape = (V, C, 3) if mode == "interreflected" else (V, C)
    return transferfile.TransferData(**extra,
        coeffs=rng.normal(size=shape), positions=rng.normal(size=(V, 3)),
        normals=np.tile([0, 1.0, 0], (V, 1)), faces=rng.integers(0, V, (F, 3)),
        albedo=np.full((V, 3), 0.5), object_id=np.zeros(V, int),
        double_sided=np.zeros(F, bool), object_names=["thing"], order=order, mode=mode,
        samples=64, bounces=2, seed=1, scene_hash="ab" * 32)


@pytest.mark.parametrize("mode", ["shadowed", "interreflected"])
def test_round_trip(tmp_path, mode):
    d = sample(mode)
    p = tmp_path / "t.npz"
    transferfile.save(p, d)
    r = transferfile.load(p, scene_hash="ab" * 32)
    for name in ("coeffs", "positions", "normals", "faces", "albedo", "object_id",
                 "double_sided"):
        a, b = getattr(d, name), getattr(r, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert r.coeffs.dtype == np.float32 and r.positions.dtype == np.float64
    assert r.faces.dtype == np.int32 and r.object_id.dtype == np.int32
    assert (r.order, r.mode, r.samples, r.bounces, r.seed) == (3, mode, 64, 2, 1)
    assert r.convention == prt.CONVENTION and r.prt_version == prt.__version__
    assert r.object_names == ["thing"]
    # no twins given: every face single-sided and traced
    assert r.twins.face_twin.dtype == np.int32 and np.all(r.twins.face_twin == -1)
    assert r.twins.n_traced == 6
    # self-describing: plain numpy can read every entry without pickles
    with np.load(p, allow_pickle=False) as z:
        assert str(z["convention"]) == prt.CONVENTION and int(z["format_version"]) == 3
        assert str(z["kind"]) == ("channel" if mode == "interreflected" else "scalar")


def test_twins_round_trip_and_are_validated(tmp_path):
    # faces 0, 1 traced (1 double-sided), face 2 the twin of face 1
    tw = np.array([-1, 2, 1])
    d = sample(F=3, twins=TwinLayer(tw, 2))
    transferfile.save(tmp_path / "t.npz", d)
    r = transferfile.load(tmp_path / "t.npz")
    np.testing.assert_array_equal(r.twins.face_twin, tw)
    assert r.twins.n_traced == 2
    for twin, n in (([-1, 2, 2], 2), ([-1, 2, 1], 3), ([-1, 2], 2), ([-1, 1, -1], 2)):
        with pytest.raises(PrtError, match="face_twin|n_traced_faces"):
            sample(F=3, twins=TwinLayer(np.array(twin), n))
    # a file whose twins do not pair up is refused as corrupt, naming the file
    _rewrite(tmp_path / "t.npz", tmp_path / "bad.npz", face_twin=np.array([0, 2, 1], np.int32))
    with pytest.raises(PrtError, match=r"bad\.npz: corrupt transfer file.*face_twin"):
        transferfile.load(tmp_path / "bad.npz")


def test_same_data_same_bytes_and_float16(tmp_path):
    d = sample()
    transferfile.save(tmp_path / "a.npz", d)
    transferfile.save(tmp_path / "b.npz", d)
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    d.coeffs = d.coeffs.astype(np.float16)
    transferfile.save(tmp_path / "h.npz", d)
    assert transferfile.load(tmp_path / "h.npz").coeffs.dtype == np.float16


def _rewrite(src, dst, drop=(), **changes):
    """Copy a transfer file replacing (or dropping) members, as another prt version would."""
    with np.load(src, allow_pickle=False) as z:
        members = {k: z[k] for k in z.files if k not in drop}
    members.update(changes)
    np.savez(dst, **members)


@pytest.mark.parametrize("mode", ["shadowed", "interreflected"])
def test_version_2_files_load_with_the_kind_of_their_mode(tmp_path, mode):
    d = sample(mode)
    transferfile.save(tmp_path / "v3.npz", d)
    _rewrite(tmp_path / "v3.npz", tmp_path / "v2.npz", drop=("kind",),
             format_version=np.int64(2))
    r = transferfile.load(tmp_path / "v2.npz")
    assert r.format_version == 2
    assert r.kind == ("channel" if mode == "interreflected" else "scalar")
    np.testing.assert_array_equal(r.coeffs, d.coeffs)
    # saving it again writes the current version, kind included
    transferfile.save(tmp_path / "again.npz", r)
    with np.load(tmp_path / "again.npz", allow_pickle=False) as z:
        assert int(z["format_version"]) == transferfile.FORMAT_VERSION == 3
        assert str(z["kind"]) == r.kind


def test_version_3_files_need_their_kind(tmp_path):
    transferfile.save(tmp_path / "a.npz", sample())
    _rewrite(tmp_path / "a.npz", tmp_path / "nokind.npz", drop=("kind",))
    with pytest.raises(PrtError, match="lacks kind"):
        transferfile.load(tmp_path / "nokind.npz")
    _rewrite(tmp_path / "a.npz", tmp_path / "other.npz", kind=np.str_("hologram"))
    with pytest.raises(PrtError, match="unknown transfer kind 'hologram'"):
        transferfile.load(tmp_path / "other.npz")
    _rewrite(tmp_path / "a.npz", tmp_path / "wrong.npz", kind=np.str_("scalar"))
    with pytest.raises(PrtError, match=r"wrong\.npz: corrupt.*expected \(10, 9\).*kind scalar"):
        transferfile.load(tmp_path / "wrong.npz")


@pytest.mark.parametrize(("change", "match"), [
    ({"format_version": np.int64(99)}, "format version 99.*reads versions 2, 3"),
    ({"format_version": np.int64(1)}, "format version 1.*re-run prt precompute"),
    ({"convention": np.str_("other-convention")}, "convention 'other-convention' differs"),
])
def test_refuses_other_version_or_convention(tmp_path, change, match):
    transferfile.save(tmp_path / "a.npz", sample())
    _rewrite(tmp_path / "a.npz", tmp_path / "b.npz", **change)
    with pytest.raises(PrtError, match=match):
        transferfile.load(tmp_path / "b.npz")


def test_refuses_other_scene_hash(tmp_path):
    transferfile.save(tmp_path / "a.npz", sample())
    with pytest.raises(PrtError, match="scene hash abababababab.*does not match.*cdcdcd"):
        transferfile.load(tmp_path / "a.npz", scene_hash="cd" * 32)
    transferfile.load(tmp_path / "a.npz")  # no expectation: accepted


def test_missing_corrupt_and_foreign_files(tmp_path):
    with pytest.raises(PrtError, match="not found"):
        transferfile.load(tmp_path / "none.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip at all")
    with pytest.raises(PrtError, match="corrupt"):
        transferfile.load(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(PrtError, match="not a prt transfer file"):
        transferfile.load(tmp_path / "other.npz")
    transferfile.save(tmp_path / "a.npz", sample())
    data = (tmp_path / "a.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(PrtError, match="corrupt"):
        transferfile.load(tmp_path / "cut.npz")


def test_inconsistent_shapes_are_refused():
    d = sample()
    with pytest.raises(PrtError, match="coeffs"):
        transferfile.TransferData(**{**d.__dict__, "coeffs": d.coeffs[:, :4]})


def test_write_is_atomic(tmp_path, monkeypatch):
    p = tmp_path / "t.npz"
    transferfile.save(p, sample())
    before = p.read_bytes()

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(np.lib.format, "write_array", boom)
    with pytest.raises(OSError):
        transferfile.save(p, sample(mode="shadowed"))
    assert p.read_bytes() == before
    assert [f.name for f in tmp_path.iterdir()] == ["t.npz"]  # no temporary left
    assert zipfile.is_zipfile(p)


def _unreadable(p):
    with pytest.raises(PrtError) as info:
        transferfile.load(p)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(str(p)), msg
    assert "not a prt transfer file" in msg or "corrupt" in msg, msg
    return msg


def test_every_unreadable_file_is_a_one_line_error_naming_it(tmp_path):
    rng = np.random.default_rng(0)
    cases = {
        "garbage.npz": b"not a zip at all",
        "random.npz": rng.integers(0, 256, 4096, dtype=np.uint8).tobytes(),
        "empty.npz": b"",
        "npy.npz": b"\x93NUMPY\x01\x00",  # a truncated bare .npy header
    }
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        msg = _unreadable(tmp_path / name)
        # numpy.load's guess for a non-zip file ("pickled data") would mislead
        assert "not a prt transfer file" in msg and "pickle" not in msg, msg
    # a zip of something else, and an .npz holding a pickled object member
    with zipfile.ZipFile(tmp_path / "text.npz", "w") as zf:
        zf.writestr("format_version.npy", "hello")
    _unreadable(tmp_path / "text.npz")
    transferfile.save(tmp_path / "a.npz", sample())
    _rewrite(tmp_path / "a.npz", tmp_path / "obj.npz",
             coeffs=np.array([{"a": 1}], dtype=object))
    _unreadable(tmp_path / "obj.npz")
    # cut anywhere, or with a flipped byte inside a member (CRC / header damage)
    data = (tmp_path / "a.npz").read_bytes()
    for k, cut in enumerate((10, 100, len(data) // 3, len(data) - 30, len(data) - 1)):
        (tmp_path / f"cut{k}.npz").write_bytes(data[:cut])
        _unreadable(tmp_path / f"cut{k}.npz")
    at = data.index(b"\x93NUMPY", data.index(b"coeffs.npy")) + 200
    flipped = data[:at] + bytes([data[at] ^ 0xFF]) + data[at + 1:]
    (tmp_path / "flip.npz").write_bytes(flipped)
    _unreadable(tmp_path / "flip.npz")
