"""Kill ``prt precompute`` at random points (chunk writes, the bounce phase, the final
write, the checkpoint's removal) and resume: the result is the uninterrupted file, byte
for byte, and nothing else is left (no checkpoint, lock or temporary file).

The kill points are drawn with a fixed seed from every event a run meets
(:mod:`support.faults`), stratified so each kind of event is hit."""

import os

import numpy as np
import pytest
import trimesh
from support.faults import Faults, Killed

from prt.cli import main

SCENE = """\
[transfer]
order = 3
mode = "interreflected"
samples = 16
seed = 5
bounces = 3

[[object]]
name = "ball"
mesh = "ball.ply"
translate = [0.0, 1.0, 0.0]
albedo = [0.6, 0.6, 0.6]

[ground]
size = [4.0, 4.0]
resolution = 70
"""


@pytest.fixture(scope="module")
def job(tmp_path_factory):
    """The scene, and the uninterrupted run's file and event sequence."""
    d = tmp_path_factory.mktemp("faults")
    trimesh.creation.icosphere(3).export(d / "ball.ply")
    (d / "scene.toml").write_text(SCENE)
    ref = d / "ref" / "t.npz"
    mp = pytest.MonkeyPatch()
    with Faults(mp, ref.parent) as faults:
        assert main(["precompute", str(d / "scene.toml"), "-o", str(ref), "-q"]) == 0
    return d, ref.read_bytes(), faults.events


def kill_points(events, n, seed):
    """``n`` distinct 1-based event indices, seeded, at least one of each event kind."""
    rng = np.random.default_rng(seed)
    kinds = sorted(set(events))
    picks = {int(rng.choice([i for i, e in enumerate(events) if e == k])) + 1 for k in kinds}
    rest = [i + 1 for i in range(len(events)) if i + 1 not in picks]
    picks |= {int(i) for i in rng.choice(rest, size=min(len(rest), n - len(picks)),
                                         replace=False)}
    return sorted(picks)


def _kill_and_resume(job, tmp_path, kill_at):
    d, ref_bytes, events = job
    work, snap = tmp_path / f"run{kill_at}", tmp_path / f"killed{kill_at}"
    out = work / "t.npz"
    mp = pytest.MonkeyPatch()
    with Faults(mp, work, kill_at=kill_at, snapshot=snap), pytest.raises(Killed):
        main(["precompute", str(d / "scene.toml"), "-o", str(out), "-q"])
    # what the kill left: resume there
    assert main(["precompute", str(d / "scene.toml"), "-o", str(snap / "t.npz"), "-q",
                 "--resume"]) == 0, events[kill_at - 1]
    assert (snap / "t.npz").read_bytes() == ref_bytes, (kill_at, events[kill_at - 1])
    left = sorted(p.name for p in snap.iterdir())
    assert left == ["t.npz"], (kill_at, events[kill_at - 1], left)
    return events[kill_at - 1]


def test_the_run_meets_every_kind_of_event(job):
    _, _, events = job
    assert {"chunk-write", "write-array", "fsync", "bounce", "clear"} <= set(events)
    assert events.count("chunk-write") >= 3 and events.count("bounce") == 3


def test_kills_at_random_points_resume_to_the_same_file(job, tmp_path):
    points = kill_points(job[2], 16, seed=14)
    survived = [_kill_and_resume(job, tmp_path, k) for k in points]
    print(f"\nfault injection: {len(points)} kills of {len(job[2])} events, "
          f"{len(survived)} survived: {sorted(set(survived))}")
    assert len(survived) == len(points)


@pytest.mark.skipif(not os.environ.get("PRT_FAULT_SWEEP"),
                    reason="the exhaustive sweep (~20 s): set PRT_FAULT_SWEEP=1")
def test_kills_at_every_event_resume_to_the_same_file(job, tmp_path):
    survived = [_kill_and_resume(job, tmp_path, k) for k in range(1, len(job[2]) + 1)]
    print(f"\nfault injection (every event): {len(survived)} kills survived")
