"""The cache checks itself: one process builds an entry while the others wait, killed renders
resume to the same bytes without leftovers, and corrupt entries are rebuilt or named."""

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bench.atomic import CorruptFileError, atomic_path, atomic_write_text
from bench.config import load_rig
from bench.dataset import build_dataset, file_sha256, load_dataset
from bench.errors import InputError
from bench.motion.catalog import find_clip
from bench.observe import Observations
from bench.observe.oracle import OracleConfig
from bench.render import RenderRequest, build_rendered_dataset
from bench.stages import marker_observations, oracle_observations
from conftest import cli_argv

TINY = {"width_px": 64, "height_px": 48}
TESTS = os.path.dirname(__file__)


def walk(end_s: float):
    """The walk clip's first `end_s` seconds (0.3 s: 9 frames per camera)."""
    return replace(find_clip("walk"), window_s=(0.0, end_s))


def rig():
    return load_rig("stereo", overrides=TINY)


def render(cache, end_s: float, verify: bool = False):
    return build_rendered_dataset(walk(end_s), rig(), RenderRequest(), cache, progress=False, verify=verify)


def tree_hashes(folder: Path) -> dict:
    """SHA-256 of every file under `folder` (manifest, GIFs, hidden files included)."""
    return {p.relative_to(folder).as_posix(): file_sha256(p) for p in sorted(folder.rglob("*")) if p.is_file()}


def leftovers(root: Path) -> list[Path]:
    """Temporary files and folders, and unfinished renders, anywhere under `root`."""
    return sorted(p for p in root.rglob("*") if p.name.startswith(".") or p.suffix in (".tmp", ".partial"))


def race_rounds(root: str, rounds: int) -> None:
    """Run in a subprocess: build the oracle dataset, its observations, the rendered dataset and
    its marker observations into `rounds` cold caches, printing one JSON line per cache."""
    clip, spec = walk(0.3), rig()
    for k in range(rounds):
        cache = Path(root) / str(k)
        ds = build_dataset(clip, spec, cache)
        obs, obs_rig = oracle_observations(ds, OracleConfig(), 0, cache)
        rendered, timing = build_rendered_dataset(clip, spec, RenderRequest(), cache, progress=False)
        markers, _, quality = marker_observations(rendered.path, cache)
        print(
            json.dumps(
                {
                    "rendered_here": timing["rendered"],
                    "dataset": tree_hashes(ds.path),
                    "render": tree_hashes(rendered.path),
                    "observations": file_sha256(obs),
                    "rig": file_sha256(obs_rig),
                    "markers": file_sha256(markers),
                    "quality": quality,
                }
            ),
            flush=True,
        )


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """Uninterrupted single-process builds: the bytes every other path must reproduce."""
    cache = tmp_path_factory.mktemp("reference")
    short, _ = render(cache, 0.3)
    long, _ = render(cache, 0.6)
    oracle = build_dataset(walk(0.3), rig(), cache)
    return cache, short, long, oracle


@pytest.mark.slow
def test_two_processes_on_one_cold_cache_build_once_and_agree(reference, tmp_path):
    """5 times in a row: two processes ask for the same entries of a cold cache at once. Each
    render happens once (the other process waits on its lock, then loads it), neither crashes,
    and both see the bytes of the single-process build."""
    _, short, _, oracle = reference
    rounds = 5
    code = (
        f"import sys; sys.path.insert(0, {TESTS!r})\n"
        f"from test_cache import race_rounds\nrace_rounds({str(tmp_path)!r}, {rounds})\n"
    )
    procs = [
        subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (_out, err) in zip(procs, outs):
        assert p.returncode == 0, err[-3000:]
    a, b = ([json.loads(line) for line in out.splitlines()] for out, _ in outs)
    assert len(a) == len(b) == rounds
    frames = short.num_frames * len(short.rig)
    for k, (x, y) in enumerate(zip(a, b)):
        assert x.pop("rendered_here") + y.pop("rendered_here") == frames, f"round {k}: rendered twice or not at all"
        assert x == y, f"round {k}: the two processes disagree"
        assert x["render"] == tree_hashes(short.path) and x["dataset"] == tree_hashes(oracle.path)
        manifest = json.loads((tmp_path / str(k) / "datasets" / short.path.name / "manifest.json").read_text())
        assert not [n for n in manifest["files"] if "/." in "/" + n or n.endswith((".tmp", ".lock"))]
    assert a[0] == a[-1]  # the same bytes every round
    assert leftovers(tmp_path) == []


#: A render in a fresh interpreter (only what it needs: start-up is most of each attempt's time).
RENDER_CODE = """from dataclasses import replace
from bench.motion.catalog import find_clip
from bench.render import RenderRequest, build_rendered_dataset
from bench.config import load_rig
build_rendered_dataset(replace(find_clip("walk"), window_s=(0.0, 0.6)), load_rig("stereo", overrides={TINY!r}),
                       RenderRequest(), {cache!r}, progress=False)
"""


@pytest.mark.slow
def test_a_render_killed_7_times_resumes_to_the_uninterrupted_bytes(reference, tmp_path):
    """SIGKILL 7 times at seeded random moments: a few frames into an attempt, or at a random
    time in its start-up (ground truth written, scene loading), at the latest when it writes its
    first frame (so an attempt never finishes, however fast the machine). The resumed render has the
    uninterrupted render's SHA-256 for every file, manifest and GIFs included, and leaves or
    lists no temporary file (the ones a kill in the middle of a write leaves are planted too, so
    the check does not depend on where the kills land)."""
    _, _, long, _ = reference
    rng = random.Random(16)
    code = RENDER_CODE.format(TINY=TINY, cache=str(tmp_path))
    partial = tmp_path / "datasets" / (long.path.name + ".partial")

    def exrs() -> int:
        return len(list(partial.glob("frames/*/*.exr")))

    for attempt in range(7):
        before = exrs()
        mid_render = attempt % 2 == 0
        target, at = before + rng.randint(1, 3), time.time() + rng.uniform(1.0, 3.5)
        proc = subprocess.Popen([sys.executable, "-c", code])
        deadline = time.time() + 120
        while (
            proc.poll() is None
            and time.time() < deadline
            and (exrs() < target if mid_render else time.time() < at and exrs() == before)
        ):
            time.sleep(0.01)
        if mid_render:
            time.sleep(rng.uniform(0.0, 0.15))
        proc.kill()  # a no-op when it has ended (and been reaped) meanwhile: no ProcessLookupError race
        status = proc.wait()
        assert status == -signal.SIGKILL, f"attempt {attempt}: ended by itself (code {status}) before its kill"
        assert not mid_render or exrs() > before, f"attempt {attempt}: no progress"
    total = long.num_frames * len(long.rig)
    done = exrs()
    assert 0 < done < total and not (tmp_path / "datasets" / long.path.name).exists()
    # what a kill in the middle of a write leaves (atomic_path's temporary names)
    (partial / "previews" / "left" / ".000003.png.k1ll3d00.tmp").write_bytes(b"\x89PNG half")
    (partial / "frames" / "left" / ".000017.exr.k1ll3d01.tmp").write_bytes(os.urandom(69_000))
    (partial / "previews" / ".left.gif.k1ll3d02.tmp").write_bytes(b"GIF89a")
    (partial / ".gt.npz.k1ll3d03.tmp").write_bytes(b"PK")
    resumed, timing = render(tmp_path, 0.6)
    assert timing["skipped"] == done and timing["rendered"] == total - done
    assert tree_hashes(resumed.path) == tree_hashes(long.path)
    assert leftovers(tmp_path) == []


def test_a_truncated_or_changed_cached_exr_is_found_and_only_its_frame_rendered_again(reference, tmp_path, capfd):
    ref_cache, short, _, _ = reference
    cache = tmp_path / "cache"
    shutil.copytree(ref_cache, cache)
    folder = cache / "datasets" / short.path.name
    exr = folder / "frames" / "right" / "000004.exr"
    exr.write_bytes(exr.read_bytes()[: exr.stat().st_size // 2])
    with pytest.raises(CorruptFileError, match="000004.exr.*truncated") as info:
        load_dataset(folder)
    assert info.value.path == str(exr) and isinstance(info.value, InputError)
    again, timing = render(cache, 0.3)
    assert timing["rendered"] == 1 and "000004.exr" in capfd.readouterr().err
    assert tree_hashes(again.path) == tree_hashes(short.path)
    # one flipped byte, same size: only a full check finds it (verify=True)
    data = bytearray(exr.read_bytes())
    data[len(data) // 2] ^= 0xFF
    exr.write_bytes(bytes(data))
    load_dataset(folder)  # sizes match: the every-load check passes
    with pytest.raises(CorruptFileError, match="000004.exr.*SHA-256"):
        load_dataset(folder, verify=True)
    again, timing = render(cache, 0.3, verify=True)
    assert timing["rendered"] == 1 and tree_hashes(again.path) == tree_hashes(short.path)


def _nan_ground_truth(folder: Path) -> None:
    """Overwrite gt.npz with NaN positions and make the manifest agree (size and hash), so only
    the finiteness check can tell."""
    gt = folder / "gt.npz"
    with np.load(gt) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["positions_m"] = np.full_like(arrays["positions_m"], np.nan)
    with atomic_path(gt) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["files"]["gt.npz"] = file_sha256(gt)
    manifest["sizes"]["gt.npz"] = gt.stat().st_size
    atomic_write_text(folder / "manifest.json", json.dumps(manifest))


def test_a_nan_or_truncated_cached_ground_truth_is_rebuilt(reference, tmp_path):
    ref_cache, short, _, oracle = reference
    cache = tmp_path / "cache"
    shutil.copytree(ref_cache, cache)
    folder = cache / "datasets" / oracle.path.name
    _nan_ground_truth(folder)
    with pytest.raises(CorruptFileError, match=r"gt\.npz: positions_m: .* NaN"):
        load_dataset(folder)
    rebuilt = build_dataset(walk(0.3), rig(), cache)
    assert np.isfinite(rebuilt.positions_m).all() and tree_hashes(rebuilt.path) == tree_hashes(oracle.path)
    gt = folder / "gt.npz"
    gt.write_bytes(gt.read_bytes()[:1000])
    with pytest.raises(CorruptFileError, match=r"gt\.npz.*truncated"):
        load_dataset(folder)
    rebuilt = build_dataset(walk(0.3), rig(), cache)
    assert tree_hashes(rebuilt.path) == tree_hashes(oracle.path)
    # a rendered dataset's ground truth: rewritten, no frame rendered again
    rendered_folder = cache / "datasets" / short.path.name
    _nan_ground_truth(rendered_folder)
    again, timing = render(cache, 0.3)
    assert timing["rendered"] == 0 and tree_hashes(again.path) == tree_hashes(short.path)


def test_truncated_observations_are_named_and_observed_again(reference, tmp_path):
    ref_cache, short, _, oracle = reference
    cache = tmp_path / "cache"
    shutil.copytree(ref_cache, cache)
    dataset = load_dataset(cache / "datasets" / oracle.path.name)
    paths = [
        oracle_observations(dataset, OracleConfig(), 0, cache)[0],
        marker_observations(cache / "datasets" / short.path.name, cache)[0],
    ]
    good = [p.read_bytes() for p in paths]
    for p, data in zip(paths, good):
        p.write_bytes(data[: len(data) // 2])
        with pytest.raises(CorruptFileError) as info:
            Observations.load_npz(p)
        assert info.value.path == str(p) and str(p) in str(info.value)
    assert oracle_observations(dataset, OracleConfig(), 0, cache)[0] == paths[0]
    assert marker_observations(cache / "datasets" / short.path.name, cache)[0] == paths[1]
    assert [p.read_bytes() for p in paths] == good
    assert leftovers(cache) == []


def test_atomic_writes_leave_nothing_when_they_fail(tmp_path):
    target = tmp_path / "x.npz"
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"half of it")
            raise RuntimeError("killed mid-write")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_two_runs_on_one_cold_cache_both_complete_with_identical_results_5_times(tmp_path, make_preset):
    """`mocapbench run` twice at once on a cold cache (rendered and oracle datasets, observations,
    the marker detector), five rounds: both exit 0 with byte-identical results tables."""
    preset = make_preset(tmp_path, "race.toml", description="two runs, one cold cache", render={"rigs": ["mono-front"]})
    env = dict(os.environ, PYTHONPATH=TESTS)
    for k in range(5):
        cache = tmp_path / f"cache{k}"
        procs = [
            subprocess.Popen(
                cli_argv(
                    "run",
                    "--preset",
                    str(preset),
                    "--cache",
                    str(cache),
                    "--out",
                    str(tmp_path / f"run{k}-{n}"),
                ),
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                text=True,
            )
            for n in range(2)
        ]
        errs = [p.communicate(timeout=300)[1] for p in procs]
        assert [p.returncode for p in procs] == [0, 0], f"round {k}: " + " / ".join(e[-1500:] for e in errs)
        tables = [(tmp_path / f"run{k}-{n}" / "results.csv").read_bytes() for n in range(2)]
        assert tables[0] == tables[1], f"round {k}: the two runs disagree"
        assert leftovers(cache) == []
