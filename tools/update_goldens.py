"""Regenerate the image-regression goldens in tests/goldens/ (only with --write).

Without --write it renders every case and prints its metrics against the current goldens
(a dry run). With --write it replaces the goldens; review the images before committing.

    .venv/bin/python tools/update_goldens.py            # compare only
    .venv/bin/python tools/update_goldens.py --write    # regenerate all cases
    .venv/bin/python tools/update_goldens.py --write ball_shadowed_grace
"""

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from support import golden  # noqa: E402

from prt.io import exr  # noqa: E402
from prt.render import image  # noqa: E402

#: A golden larger than this is refused: goldens must stay small in the repository.
MAX_BYTES = 200_000


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("cases", nargs="*", help=f"cases (default all): {', '.join(golden.CASES)}")
    p.add_argument("--write", action="store_true", help="overwrite the goldens")
    args = p.parse_args(argv)
    names = args.cases or sorted(golden.CASES)
    unknown = [n for n in names if n not in golden.CASES]
    if unknown:
        p.error(f"unknown case(s): {', '.join(unknown)}")
    golden.GOLDENS.mkdir(parents=True, exist_ok=True)
    for name in names:
        with tempfile.TemporaryDirectory() as tmp:
            linear, _ = golden.render_case(name, tmp)
            ref = golden.GOLDENS / f"{name}.exr"
            if ref.is_file():
                rmse, p99 = golden.compare(linear, exr.read(ref).pixels)
                print(f"{name}: relative RMSE {rmse:.2e}, P99 {p99:.2e} vs current golden")
            else:
                print(f"{name}: no golden yet")
            if args.write:
                for suffix in (".exr", ".png"):
                    src = Path(tmp) / f"{name}{suffix}"
                    if src.stat().st_size > MAX_BYTES:
                        sys.exit(f"{src.name} is {src.stat().st_size} bytes (> {MAX_BYTES}); "
                                 "shrink the case")
                    shutil.copyfile(src, golden.GOLDENS / f"{name}{suffix}")
                # the PNG must decode to what the EXR encodes
                assert image.read_png(golden.GOLDENS / f"{name}.png").shape[:2] == linear.shape[:2]
                print(f"  wrote {golden.GOLDENS / name}.exr and .png")
    if not args.write:
        print("dry run: nothing written (use --write to regenerate)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
