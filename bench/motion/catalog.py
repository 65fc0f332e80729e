"""The clip catalog: embedded DeepMimic clips plus BVH files from user folders.

Folders come from ``--clips DIR`` and from the environment variable
``MOCAPBENCH_CLIPS`` (paths separated by ``os.pathsep``). A clip's name is the
DeepMimic clip name (``walk``) or the BVH file stem (``131_01``).
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .bvh import read_bvh, write_bvh
from .canonical import to_canonical
from .contacts import foot_contacts
from .core import ClipError, Motion
from .deepmimic import clip_paths, read_deepmimic

ENV_CLIPS = "MOCAPBENCH_CLIPS"


@dataclass(frozen=True)
class ClipRef:
    """A clip the catalog knows: name, source format ("deepmimic" | "bvh") and file; optionally a
    time window (start, end) in s of the file's frames (a preset's ``[clip_windows]``)."""

    name: str
    source: str
    path: Path
    window_s: tuple[float, float] | None = None

    def load(self, **bvh_options) -> Motion:
        if self.source == "deepmimic":
            motion = read_deepmimic(self.path, name=self.name)
        else:
            motion = read_bvh(self.path, name=self.name, **bvh_options)
        return motion if self.window_s is None else motion.window(*self.window_s)


def clip_dirs(dirs: list[str | Path] | None = None) -> list[Path]:
    """The user folders: the given ones, then those in MOCAPBENCH_CLIPS."""
    env = [d for d in os.environ.get(ENV_CLIPS, "").split(os.pathsep) if d]
    return [Path(d) for d in list(dirs or []) + env]


def catalog(dirs: list[str | Path] | None = None) -> list[ClipRef]:
    """Every clip: the embedded DeepMimic ones, then BVH files in the folders (sorted).

    Raises ClipError for a folder that does not exist, holds no BVH file, or a
    name that two clips share.
    """
    refs = [ClipRef(name, "deepmimic", path) for name, path in clip_paths().items()]
    for folder in clip_dirs(dirs):
        if not folder.is_dir():
            raise ClipError(folder, None, "clip folder does not exist")
        files = sorted(folder.glob("*.bvh")) + sorted(folder.glob("*.BVH"))
        if not files:
            raise ClipError(folder, None, "no clips (*.bvh) in this folder")
        refs += [ClipRef(f.stem, "bvh", f) for f in files]
    seen: dict[str, ClipRef] = {}
    for ref in refs:
        if ref.name in seen and seen[ref.name].path.resolve() != ref.path.resolve():
            raise ClipError(ref.path, None, f"clip name '{ref.name}' is also used by {seen[ref.name].path}")
        seen.setdefault(ref.name, ref)
    return list(seen.values())


def find_clip(name: str, dirs: list[str | Path] | None = None) -> ClipRef:
    """A clip by catalog name, or by the path of a BVH / DeepMimic file."""
    path = Path(name)
    if path.suffix.lower() in (".bvh", ".txt", ".json") and path.is_file():
        return ClipRef(path.stem, "bvh" if path.suffix.lower() == ".bvh" else "deepmimic", path)
    refs = {r.name: r for r in catalog(dirs)}
    if name not in refs:
        raise ClipError(None, None, f"unknown clip '{name}' (known: {', '.join(refs)})")
    return refs[name]


def load_clip(name: str, dirs: list[str | Path] | None = None, **bvh_options) -> Motion:
    """Load a clip by catalog name or file path (source skeleton, with rotations)."""
    return find_clip(name, dirs).load(**bvh_options)


def summarize(ref: ClipRef, motion: Motion) -> dict:
    """One catalog row: name, source, fps, frames, duration (s), height (m), contact share per foot."""
    rest = to_canonical(motion).skeleton.rest_positions_m()
    contact = foot_contacts(motion).fraction()
    return {
        "name": ref.name,
        "source": ref.source,
        "fps": motion.fps,
        "frames": motion.num_frames,
        "duration_s": motion.duration_s,
        "height_m": float(np.ptp(rest[:, 1])),
        "contact_left": float(contact[0]),
        "contact_right": float(contact[1]),
    }


# --------------------------------------------------------------------------- CLI

def _cmd_clips(args: argparse.Namespace) -> int:
    if args.export:
        name, out = args.export
        motion = load_clip(name, args.clips)
        write_bvh(motion, out)
        print(f"wrote {out}: {motion.name}, {motion.num_frames} frames at {motion.fps:g} fps, metres")
        return 0
    refs = catalog(args.clips)
    rows = [summarize(ref, ref.load()) for ref in _progress(refs, "reading clips")]
    _print_table(rows)
    if any(ref.source == "bvh" and "cmu" in (part.lower() for part in ref.path.parts) for ref in refs):
        print("CMU clips: data obtained from mocap.cs.cmu.edu; the database was created with funding from "
              "NSF EIA-0196217.")
    return 0


def _progress(items, label):
    from rich.progress import track

    return track(items, description=label, transient=True, disable=not sys.stderr.isatty())


def _print_table(rows: list[dict]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{len(rows)} clips")
    for col, justify in (("name", "left"), ("source", "left"), ("fps", "right"), ("frames", "right"),
                         ("duration (s)", "right"), ("height (m)", "right"), ("contact L (%)", "right"),
                         ("contact R (%)", "right")):
        table.add_column(col, justify=justify, no_wrap=True)
    for r in rows:
        table.add_row(r["name"], r["source"], f"{r['fps']:g}", str(r["frames"]), f"{r['duration_s']:.2f}",
                      f"{r['height_m']:.2f}", f"{100 * r['contact_left']:.0f}", f"{100 * r['contact_right']:.0f}")
    Console(width=max(110, Console().width)).print(table)


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "clips",
        help="list the motion clips (embedded DeepMimic + BVH folders) or export one as BVH",
        description="List every clip the benchmark can use: the 15 DeepMimic clips embedded in pybullet's data "
        f"package and the BVH files in --clips folders and ${ENV_CLIPS}. Columns: frame rate, frames, duration "
        "(s), performer height (m, rest pose) and the share of frames each foot is on the ground (%).",
    )
    p.add_argument("--clips", action="append", metavar="DIR", help="folder with .bvh clips (repeatable)")
    p.add_argument("--export", nargs=2, metavar=("NAME", "OUT.bvh"),
                   help="write clip NAME as a BVH file in metres (Z Y X rotation channels)")
    p.set_defaults(func=_cmd_clips)
