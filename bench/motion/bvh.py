"""BVH reader and writer.

Reader: any rotation channel order per joint, position channels on any joint,
``End Site`` leaves (named ``<parent>_End``), ``Frame Time``. Lengths are
converted to metres with a given ``unit_scale`` or one detected from the
performer's rest-pose size (metres, centimetres, millimetres, inches or CMU
units, where x 0.056444 = m). A leading T-pose frame, as cgspeed's CMU exports
have, is detected and dropped unless ``keep_tpose=True``.

Physical ranges (ClipError naming the file and line): at least 2 frames; ``Frame Time``
between 1e-4 and 1 s (1 to 10,000 fps); every OFFSET and channel value within ±1e7 file
units (degrees for rotations: 10 km in millimetres, 27,000 turns), so nothing overflows
later; after unit scaling, a performer 0.3 to 3 m tall (the vertical extent of the rest
pose, `bench.motion.core.performer_height_m`) and every joint within 10 km of the origin.

Position channels give the joint's local position (they replace its OFFSET),
as Blender and MotionBuilder read them. Rotation channels ``Zrotation
Yrotation Xrotation`` mean ``R = Rz @ Ry @ Rx`` (intrinsic, scipy "ZYX").
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..atomic import atomic_write_text
from .core import FRAME_TIME_RANGE_S, MIN_FRAMES, ClipError, LocalPose, Motion, Skeleton, motion_from_local

#: Metres per file unit for the units we recognise.
UNIT_SCALES = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "cmu": 0.056444}
_TYPICAL_HEIGHT_M = 1.7
_AXES = {"X": 0, "Y": 1, "Z": 2}
#: Largest magnitude of an OFFSET or channel value, file units (or degrees).
MAX_FILE_VALUE = 1e7


@dataclass
class _Joint:
    name: str
    parent: int
    offset: np.ndarray
    channels: list[str]
    line: int


class _Tokens:
    """Whitespace tokens with their line numbers."""

    def __init__(self, path: Path, lines: list[str]):
        self.path = path
        self.items = [(tok, i + 1) for i, line in enumerate(lines) for tok in line.split()]
        self.pos = 0

    def next(self, what: str) -> tuple[str, int]:
        if self.pos >= len(self.items):
            line = self.items[-1][1] if self.items else 1
            raise ClipError(self.path, None, f"file ends while reading the hierarchy (expected {what})", line=line)
        tok = self.items[self.pos]
        self.pos += 1
        return tok

    def expect(self, word: str) -> int:
        tok, line = self.next(word)
        if tok != word:
            raise ClipError(self.path, None, f"expected '{word}', found '{tok}'", line=line)
        return line

    def number(self, what: str) -> float:
        tok, line = self.next(what)
        try:
            value = float(tok)
        except ValueError:
            raise ClipError(self.path, None, f"expected a number for {what}, found '{tok}'", line=line) from None
        if not np.isfinite(value):
            raise ClipError(self.path, None, f"non-finite {what}: {tok}", line=line)
        if abs(value) > MAX_FILE_VALUE:
            raise ClipError(self.path, None, f"{what} {tok} is beyond ±{MAX_FILE_VALUE:g} file units", line=line)
        return value


def _parse_hierarchy(tokens: _Tokens) -> list[_Joint]:
    path = tokens.path
    tokens.expect("HIERARCHY")
    tok, line = tokens.next("ROOT")
    if tok != "ROOT":
        raise ClipError(path, None, f"expected 'ROOT', found '{tok}'", line=line)
    joints: list[_Joint] = []

    def joint_body(name: str, parent: int, line: int, end_site: bool):
        tokens.expect("{")
        tokens.expect("OFFSET")
        offset = np.array([tokens.number("OFFSET") for _ in range(3)])
        channels: list[str] = []
        index = len(joints)
        joints.append(_Joint(name, parent, offset, channels, line))
        if end_site:
            tokens.expect("}")
            return
        tokens.expect("CHANNELS")
        count_tok, cline = tokens.next("channel count")
        if not count_tok.isdigit():
            raise ClipError(path, None, f"expected a channel count, found '{count_tok}'", line=cline)
        for _ in range(int(count_tok)):
            ch, chl = tokens.next("channel name")
            if len(ch) != 9 or ch[0] not in _AXES or ch[1:] not in ("position", "rotation"):
                raise ClipError(path, None, f"unknown channel '{ch}'", line=chl)
            channels.append(ch)
        while True:
            tok, tline = tokens.next("JOINT, End Site or '}'")
            if tok == "}":
                return
            if tok == "JOINT":
                child, cl = tokens.next("joint name")
                joint_body(child, index, cl, end_site=False)
            elif tok == "End":
                tokens.expect("Site")
                joint_body(f"{name}_End", index, tline, end_site=True)
            else:
                raise ClipError(path, None, f"expected JOINT, End Site or '}}', found '{tok}'", line=tline)

    name, line = tokens.next("root name")
    joint_body(name, -1, line, end_site=False)
    names = [j.name for j in joints]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup:
        raise ClipError(path, None, f"joint name '{dup}' appears twice")
    return joints


def _parse_motion(path: Path, lines: list[str], start: int, channels: list[str]) -> tuple[np.ndarray, float]:
    """Frames [F, C] and frame time (s) from the MOTION section starting at 0-based line `start`.

    channels: one label per column (``"Hips Xposition"``), for the messages.
    """
    num_channels = len(channels)
    header = [(i, lines[i].strip()) for i in range(start + 1, min(start + 3, len(lines)))]
    if len(header) < 2 or not header[0][1].startswith("Frames:") or not header[1][1].startswith("Frame Time:"):
        raise ClipError(path, None, "MOTION must be followed by 'Frames: N' and 'Frame Time: T'", line=start + 2)
    try:
        n_frames = int(header[0][1].split(":", 1)[1])
    except ValueError:
        raise ClipError(path, None, f"bad frame count '{header[0][1]}'", line=header[0][0] + 1) from None
    try:
        frame_time = float(header[1][1].split(":", 1)[1])
    except ValueError:
        raise ClipError(path, None, f"bad frame time '{header[1][1]}'", line=header[1][0] + 1) from None
    if n_frames <= 0:
        raise ClipError(path, None, "the clip has zero frames", line=header[0][0] + 1)
    if n_frames < MIN_FRAMES:
        raise ClipError(
            path, None, f"the clip has {n_frames} frame; at least {MIN_FRAMES} are needed", line=header[0][0] + 1
        )
    lo, hi = FRAME_TIME_RANGE_S
    if not (np.isfinite(frame_time) and lo * (1 - 1e-9) <= frame_time <= hi * (1 + 1e-9)):
        raise ClipError(
            path,
            None,
            f"Frame Time {frame_time:g} s is outside {lo:g} .. {hi:g} s ({1 / hi:g} to {1 / lo:,.0f} fps)",
            line=header[1][0] + 1,
        )
    first = start + 3
    body = [(i + 1, ln.split()) for i, ln in enumerate(lines[first:], start=first) if ln.strip()]
    if len(body) < n_frames:
        last = body[-1][0] if body else first
        raise ClipError(path, None, f"truncated: header says {n_frames} frames, file has {len(body)}", line=last)
    if len(body) > n_frames:
        raise ClipError(
            path,
            None,
            f"{len(body) - n_frames} more motion lines than the {n_frames} frames declared",
            line=body[n_frames][0],
        )
    for lineno, values in body:
        if len(values) != num_channels:
            raise ClipError(path, None, f"expected {num_channels} values, got {len(values)}", line=lineno)
    try:
        data = np.array([v for _, v in body], dtype=np.float64)
    except ValueError:
        for lineno, values in body:
            for v in values:
                try:
                    float(v)
                except ValueError:
                    raise ClipError(path, None, f"non-numeric value '{v}'", line=lineno) from None
        raise
    bad = np.argwhere(~np.isfinite(data))
    if bad.size:
        raise ClipError(path, None, f"NaN or Inf value in channel {int(bad[0, 1])}", line=body[bad[0, 0]][0])
    bad = np.argwhere(np.abs(data) > MAX_FILE_VALUE)
    if bad.size:
        row, col = int(bad[0, 0]), int(bad[0, 1])
        raise ClipError(
            path,
            None,
            f"value {data[row, col]:g} in channel {col} ({channels[col]}) is beyond ±{MAX_FILE_VALUE:g}",
            line=body[row][0],
        )
    return data, frame_time


def _local_pose(joints: list[_Joint], data: np.ndarray, scale: float) -> LocalPose:
    """Local rotations and translations [F, J, ...] from channel data (vectorised over frames)."""
    f, n = data.shape[0], len(joints)
    rotations = np.tile([0.0, 0.0, 0.0, 1.0], (f, n, 1))
    translations = np.repeat(np.array([j.offset for j in joints])[None] * scale, f, axis=0)
    col = 0
    for k, joint in enumerate(joints):  # per joint, each step vectorised over all frames
        rot_axes = "".join(ch[0] for ch in joint.channels if ch.endswith("rotation"))
        rot_cols = [col + i for i, ch in enumerate(joint.channels) if ch.endswith("rotation")]
        pos = [(col + i, _AXES[ch[0]]) for i, ch in enumerate(joint.channels) if ch.endswith("position")]
        if rot_axes:
            rotations[:, k] = Rotation.from_euler(rot_axes.upper(), data[:, rot_cols], degrees=True).as_quat()
        for c, axis in pos:
            translations[:, k, axis] = data[:, c] * scale
        col += len(joint.channels)
    return LocalPose(rotations, translations)


def detect_unit_scale(skeleton_rest_m: np.ndarray) -> tuple[str, float]:
    """The unit whose conversion makes the rest-pose extent closest to a person's height.

    skeleton_rest_m: float[J, 3] rest positions in file units (scale 1).
    """
    extent = float(np.max(np.ptp(skeleton_rest_m, axis=0)))
    if extent <= 0:
        return "m", 1.0
    unit = min(UNIT_SCALES, key=lambda u: abs(np.log(extent * UNIT_SCALES[u] / _TYPICAL_HEIGHT_M)))
    return unit, UNIT_SCALES[unit]


def _tpose_first_frame(positions: np.ndarray) -> bool:
    """True when frame 0 jumps far from a clip that is otherwise continuous.

    cgspeed exports start with a T-pose: the mean root-relative joint step
    0 -> 1 is over 5 cm and over 5x the 99th percentile of the other steps.
    """
    if positions.shape[0] < 3:
        return False
    rel = positions - positions[:, :1]
    steps = np.linalg.norm(np.diff(rel, axis=0), axis=-1).mean(axis=1)
    return bool(steps[0] > max(0.05, 5.0 * np.percentile(steps[1:], 99)))


def read_bvh(
    path: str | Path, unit_scale: float | str | None = None, keep_tpose: bool = False, name: str | None = None
) -> Motion:
    """Read a BVH file into a Motion (metres, Y up, frames at i / fps).

    unit_scale: metres per file unit, a unit name from UNIT_SCALES, or None to detect.
    keep_tpose: keep a detected leading T-pose frame instead of dropping it.

    Raises ClipError naming the file (and line) for a malformed file or one outside the
    physical ranges in the module docstring.
    """
    path = Path(path)
    try:
        text = path.read_text(errors="strict")
    except (OSError, UnicodeDecodeError) as exc:
        raise ClipError(path, None, f"cannot read: {exc}") from exc
    lines = text.splitlines()
    motion_at = next((i for i, ln in enumerate(lines) if ln.strip() == "MOTION"), None)
    if motion_at is None:
        raise ClipError(path, None, "no MOTION section")
    joints = _parse_hierarchy(_Tokens(path, lines[:motion_at]))
    data, frame_time = _parse_motion(path, lines, motion_at, [f"{j.name} {ch}" for j in joints for ch in j.channels])

    raw = Skeleton(
        tuple(j.name for j in joints), np.array([j.parent for j in joints]), np.array([j.offset for j in joints])
    )
    if unit_scale is None:
        unit, scale = detect_unit_scale(raw.rest_positions_m())
    elif isinstance(unit_scale, str):
        if unit_scale not in UNIT_SCALES:
            raise ClipError(path, None, f"unknown unit '{unit_scale}' (known: {', '.join(UNIT_SCALES)})")
        unit, scale = unit_scale, UNIT_SCALES[unit_scale]
    else:
        unit, scale = "given", float(unit_scale)
        if not (np.isfinite(scale) and scale > 0):
            raise ClipError(
                path, None, f"unit_scale must be a positive number of metres per file unit, got {unit_scale}"
            )
    skeleton = Skeleton(raw.joint_names, raw.parents, raw.offsets_m * scale)
    fps = 1.0 / frame_time
    if abs(fps - round(fps)) < 1e-3 * fps:  # "Frame Time: .0083333" is 120 fps
        fps = float(round(fps))
    local = _local_pose(joints, data, scale)
    source = {
        "name": name or path.stem,
        "format": "bvh",
        "path": str(path),
        "unit": unit,
        "unit_scale": scale,
        "tpose_dropped": False,
    }
    motion = motion_from_local(skeleton, local, fps, source)
    if not keep_tpose and _tpose_first_frame(motion.positions_m):
        source["tpose_dropped"] = True
        local = LocalPose(local.rotations[1:], local.translations_m[1:])
        motion = motion_from_local(skeleton, local, fps, source)
    return motion


def _fmt(values: np.ndarray, decimals: int) -> str:
    """Numbers in fixed notation (``-0.000000`` written as ``0.000000``)."""
    texts = (f"{v:.{decimals}f}" for v in values)
    return " ".join(t[1:] if t[0] == "-" and not t.strip("-0.") else t for t in texts)


#: Decimals written: lengths (nanometres in a metre file, so a 10-joint chain stays far
#: inside 1e-6 m) and angles (degrees; 1e-6 degree moves a 2 m limb by 2e-8 m).
LENGTH_DECIMALS, ANGLE_DECIMALS = 9, 6


def write_bvh(motion: Motion, path: str | Path, unit_scale: float = 1.0) -> Path:
    """Write a Motion with local rotations as BVH (atomically), lengths in metres / unit_scale.

    Every leaf of the tree (the head top, the wrist or hand tips, the toe tips) is an
    ``End Site`` with its real rest offset from its parent and no channels, as
    Blender's importer expects: a leaf's rotation moves no joint. Read back, a leaf
    is named ``<parent>_End`` (the reader's convention; ``bench.motion.canonical``
    maps those names too). A leaf is kept as a joint only where an End Site cannot
    stand for it: its local translation varies over the clip, or its parent has
    another leaf child (two End Sites would read back under the same name).
    Joints get ``Zrotation Yrotation Xrotation`` channels; the root, and any joint
    whose local translation varies, also ``Xposition Yposition Zposition`` first.
    Numbers are fixed-point: lengths with LENGTH_DECIMALS, angles with ANGLE_DECIMALS.
    """
    if motion.local is None or motion.joint_weights is not None:
        raise ValueError(
            f"{motion.name}: BVH needs the source tree with local rotations "
            "(write the clip as read, not a positions-only or canonical motion)"
        )
    sk, local = motion.skeleton, motion.local
    children = [[] for _ in range(sk.num_joints)]
    for j in range(1, sk.num_joints):
        children[sk.parents[j]].append(j)
    moving = np.ptp(local.translations_m, axis=0).max(axis=1) > 1e-12
    has_pos = [j == 0 or bool(moving[j]) for j in range(sk.num_joints)]
    leaves_of = [[c for c in children[j] if not children[c]] for j in range(sk.num_joints)]
    end_site = [
        j > 0 and not children[j] and not has_pos[j] and len(leaves_of[sk.parents[j]]) == 1
        for j in range(sk.num_joints)
    ]
    out: list[str] = ["HIERARCHY"]
    order: list[int] = []

    def emit(j: int, depth: int):
        pad = "\t" * depth
        if end_site[j]:
            offset = _fmt(sk.offsets_m[j] / unit_scale, LENGTH_DECIMALS)
            out.extend([f"{pad}End Site", f"{pad}{{", f"{pad}\tOFFSET {offset}", f"{pad}}}"])
            return
        order.append(j)
        out.append(f"{pad}{'ROOT' if j == 0 else 'JOINT'} {sk.joint_names[j]}")
        out.append(f"{pad}{{")
        offset = np.zeros(3) if j == 0 else sk.offsets_m[j]
        out.append(f"{pad}\tOFFSET {_fmt(offset / unit_scale, LENGTH_DECIMALS)}")
        chans = ["Xposition", "Yposition", "Zposition"] if has_pos[j] else []
        chans += ["Zrotation", "Yrotation", "Xrotation"]
        out.append(f"{pad}\tCHANNELS {len(chans)} {' '.join(chans)}")
        for c in children[j]:
            emit(c, depth + 1)
        out.append(f"{pad}}}")

    emit(0, 0)
    idx = np.array(order)
    n = motion.num_frames
    euler = Rotation.from_quat(local.rotations[:, idx].reshape(-1, 4)).as_euler("ZYX", degrees=True)
    euler = euler.reshape(n, len(idx), 3)
    cols, decimals = [], []
    for k, j in enumerate(idx):
        if has_pos[j]:
            cols.append(local.translations_m[:, j] / unit_scale)
            decimals += [LENGTH_DECIMALS] * 3
        cols.append(euler[:, k])
        decimals += [ANGLE_DECIMALS] * 3
    table = np.concatenate(cols, axis=1)
    out += ["MOTION", f"Frames: {n}", f"Frame Time: {1.0 / motion.fps:.10f}"]
    out += [" ".join(_fmt(row[c : c + 3], decimals[c]) for c in range(0, len(row), 3)) for row in table]
    path = Path(path)
    atomic_write_text(path, "\n".join(out) + "\n")
    return path
