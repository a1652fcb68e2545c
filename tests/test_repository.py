"""Guards on the repository itself: it stays small enough to clone fast in CI."""

import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Any tracked file: 1 MiB. Shipped meshes are decimated, maps are 256x128.
MAX_FILE = 1 << 20
#: Image-regression goldens are small by design (128x96): 256 KiB each.
MAX_GOLDEN = 256 << 10


def tracked_files():
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True,
                             check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return [ROOT / p for p in out.decode().split("\0") if p]


def test_no_large_files():
    big = [(p.relative_to(ROOT), p.stat().st_size) for p in tracked_files()
           if p.is_file() and p.stat().st_size > MAX_FILE]
    assert not big, f"tracked files over {MAX_FILE} bytes: {big}"


def test_goldens_are_small():
    goldens = [p for p in (ROOT / "tests" / "goldens").iterdir() if p.is_file()]
    assert goldens
    big = [(p.name, p.stat().st_size) for p in goldens if p.stat().st_size > MAX_GOLDEN]
    assert not big, f"goldens over {MAX_GOLDEN} bytes: {big}"


def test_no_test_module_imports_another():
    """Tests share code through tests/support only (pytest's prepend import mode puts
    tests/ on sys.path for it): importing a test module from another, or from a tool,
    ties the two files together and collects the imported module's tests twice."""
    import ast

    found = []
    for path in sorted([*(ROOT / "tests").rglob("*.py"), *(ROOT / "tools").glob("*.py")]):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                names = [node.module]
            else:
                continue
            found += [f"{path.relative_to(ROOT)}:{node.lineno}: imports {n}" for n in names
                      if n.split(".")[0].startswith("test_") or n.split(".")[0] == "conftest"]
    assert not found, found


def test_ruff_is_clean():
    """The strict lint settings of pyproject.toml (print only in the CLI and tools)."""
    import shutil
    import sys

    ruff = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    if ruff is None:
        pytest.skip("ruff is not installed")
    res = subprocess.run([ruff, "check", "--no-cache", "prt", "tests", "tools"], cwd=ROOT,
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
