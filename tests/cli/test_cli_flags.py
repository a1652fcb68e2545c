"""The library names parameters, the CLI names flags: a ParamError raised anywhere below a
subcommand is printed with the flag of its parameter (prt.cli.options.flag_of)."""

import argparse

import numpy as np
import pytest

from prt.cli import main
from prt.cli.options import flag_of
from prt.errors import ParamError
from prt.io import exr

OBJ = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("flags")
    (d / "t.obj").write_text(OBJ)
    exr.write(d / "sky.exr", np.ones((8, 16, 3), np.float32))
    (d / "s.toml").write_text(
        '[camera]\norigin = [2, 2, 2]\ntarget = [0, 0, 0]\nvfov = 40\nwidth = 8\nheight = 8\n'
        '[lighting]\nenvmap = "sky.exr"\n[transfer]\norder = 2\nsamples = 8\n'
        '[[object]]\nmesh = "t.obj"\n')
    assert main(["precompute", str(d / "s.toml"), "-o", str(d / "t.npz"), "-q"]) == 0
    return d


def _err(capsys, argv):
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and err[-1].startswith("prt: error: "), err
    return err[-1][len("prt: error: "):]


@pytest.mark.parametrize(("args", "message"), [
    (["precompute", "{s}", "-o", "{d}/x.npz", "--samples", "0"],
     "--samples must be a positive integer, got 0"),
    (["precompute", "{s}", "-o", "{d}/x.npz", "--order", "99"],
     "--order must be an integer in 1..64, got 99"),
    (["precompute", "{s}", "-o", "{d}/x.npz", "--tolerance", "-1"],
     "--tolerance must be a positive number, got -1.0"),
    (["precompute", "{s}", "-o", "{d}/x.npz", "--threads", "0"],
     "--threads must be a positive integer, got 0"),
    (["render", "{s}", "-t", "{d}/t.npz", "-o", "{d}/x.png", "--spp", "0"],
     "--spp must be an integer in 1..256, got 0"),
    (["render", "{s}", "-t", "{d}/t.npz", "-o", "{d}/x.png", "--background", "pink"],
     "--background must be envmap, sh, transparent, black, white, grey or R,G,B"),
    (["relight", "{s}", "-t", "{d}/t.npz", "-o", "{d}/r", "--frames", "2", "--spin", "w"],
     "--spin must be x, y, z (optionally signed) or X,Y,Z, got 'w'"),
    (["light", "{d}/sky.exr", "-o", "{d}/l.json", "--order", "0"],
     "--order must be an integer in 1..64, got 0"),
    (["light", "{d}/sky.exr", "-o", "{d}/l.json", "--layout", "angular"],
     "--layout angular does not fit envmap"),
    (["demo", "--scene", "{s}", "-o", "{d}/demo", "--samples", "-2"],
     "--samples must be a positive integer, got -2"),
])
def test_errors_name_the_flag(files, capsys, args, message):
    argv = [a.format(s=files / "s.toml", d=files) for a in args]
    assert _err(capsys, argv).startswith(message)


def test_flag_of_finds_destinations_and_declared_names():
    p = argparse.ArgumentParser()
    p.add_argument("-n", "--samples", type=int)
    p.add_argument("--spin")
    p.add_argument("scene")
    p.set_defaults(param_flags={"axis": "--spin"})
    assert flag_of(p, "samples") == "--samples"
    assert flag_of(p, "axis") == "--spin"
    assert flag_of(p, "scene") is None  # a positional: no flag to name
    assert flag_of(p, "colour") is None and flag_of(None, "samples") is None
    e = ParamError("samples", "must be a positive integer, got 0")
    assert e.renamed("--samples") == "--samples must be a positive integer, got 0"
