"""COCO-17 keypoints on the rendered mesh: anny's keypoint regressor, read without torch.

anny (Apache-2.0) ships ``anny/data/keypoints/coco.pth``: a dict keypoint name -> float32[19158],
one weight per base.obj vertex (about 300 non-zero, summing to 1), defining COCO's 17 keypoints
(landmarks on the body surface, as a 2D detector such as MediaPipe reports them) on the very
mesh `bench.body.human` renders. A keypoint is the weighted mean of the skinned vertices:
``keypoints_m[F, 17, 3] = W[17, V] @ vertices_m[F, V, 3]``.

The file is a torch zip (``<root>/data.pkl`` plus raw little-endian storage ``<root>/data/<key>``);
`read_torch_zip` unpickles it with a `pickle.Unpickler` whose ``find_class`` maps torch's
``_rebuild_tensor_v2`` and storage classes to numpy readers of those bytes (nothing else is
allowed), so torch is never imported. `convert_coco` writes the non-zero weights once into a small
npz at set-up (``make``: ``$(VENV)/share/mocapbench/coco17.npz``, beside the anny install it
derives from, not in the cache folder, which runs may wipe; ``python -m bench.body.keypoints OUT``);
`coco_weights` reads it (cached) and maps it onto a `HumanBody`'s kept vertices.
"""

from __future__ import annotations

import io
import pickle
import sys
import zipfile
from collections import OrderedDict
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..atomic import atomic_write_bytes
from .human import HumanBody, anny_data_dir, read_obj

#: COCO's arm and leg keypoints, left then right per joint: the names and order MediaPipe's BlazePose
#: landmarks share (`bench.observe.pose_detector.LANDMARKS`).
COCO_ARMS = ("left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist")
COCO_LEGS = ("left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle")
COCO_KEYPOINTS = ("nose", "left_eye", "right_eye", "left_ear", "right_ear", *COCO_ARMS, *COCO_LEGS)
#: Where `make` writes the converted regressor (inside the venv that holds the anny wheel).
COCO_NPZ = Path(sys.prefix) / "share" / "mocapbench" / "coco17.npz"

_STORAGE_DTYPES = {
    "FloatStorage": np.float32,
    "DoubleStorage": np.float64,
    "HalfStorage": np.float16,
    "LongStorage": np.int64,
    "IntStorage": np.int32,
    "ShortStorage": np.int16,
    "CharStorage": np.int8,
    "ByteStorage": np.uint8,
    "BoolStorage": np.bool_,
}


def _rebuild_tensor_v2(storage, storage_offset, size, stride, requires_grad=False, backward_hooks=None, *_):
    """A numpy view of a storage, as torch's ``_rebuild_tensor_v2`` builds a tensor (strides in items)."""
    itemsize = storage.dtype.itemsize
    return np.lib.stride_tricks.as_strided(
        storage[storage_offset:], shape=tuple(size), strides=tuple(s * itemsize for s in stride)
    ).copy()


class _TorchZipUnpickler(pickle.Unpickler):
    """Unpickles a torch zip's data.pkl into numpy arrays; refuses any class but the few a
    tensor dict needs."""

    def __init__(self, file, archive: zipfile.ZipFile, root: str):
        super().__init__(file)
        self._archive, self._root = archive, root

    def find_class(self, module: str, name: str):
        if module == "torch._utils" and name == "_rebuild_tensor_v2":
            return _rebuild_tensor_v2
        if module == "torch" and name in _STORAGE_DTYPES:
            return _STORAGE_DTYPES[name]
        if module == "collections" and name == "OrderedDict":
            return OrderedDict
        raise pickle.UnpicklingError(f"refusing {module}.{name} in a torch file (only tensors are read)")

    def persistent_load(self, pid):
        # ('storage', storage class (a numpy dtype here), key, location, number of items)
        kind, dtype, key, _location, count = pid
        if kind != "storage":
            raise pickle.UnpicklingError(f"unknown persistent id {kind!r}")
        raw = self._archive.read(f"{self._root}/data/{key}")
        return np.frombuffer(raw, dtype=np.dtype(dtype).newbyteorder("<"), count=count)


def read_torch_zip(path: str | Path) -> dict:
    """The object in a torch zip file (e.g. a dict name -> tensor), tensors as numpy arrays."""
    with zipfile.ZipFile(path) as archive:
        pkl = [n for n in archive.namelist() if n.endswith("/data.pkl")]
        if len(pkl) != 1:
            raise ValueError(f"{path}: expected one <root>/data.pkl in the torch zip, found {len(pkl)}")
        root = pkl[0][: -len("/data.pkl")]
        order = f"{root}/byteorder"
        if order in archive.namelist() and archive.read(order).strip() != b"little":
            raise ValueError(f"{path}: big-endian storage is not supported")
        with archive.open(pkl[0]) as fh:
            return _TorchZipUnpickler(fh, archive, root).load()


def coco_pth_path() -> Path:
    """anny's COCO regressor (``anny/data/keypoints/coco.pth``)."""
    return anny_data_dir().parent / "keypoints" / "coco.pth"


def convert_coco(out: str | Path, pth: str | Path | None = None) -> Path:
    """Write the COCO-17 regressor as npz: ``names`` str[17], and per keypoint k its base.obj
    vertex indices and weights concatenated (``vertex``, ``weight``) with ``start`` int[18]
    offsets. Checks the length matches base.obj and each keypoint's weights sum to 1."""
    state = read_torch_zip(pth or coco_pth_path())
    missing = [k for k in COCO_KEYPOINTS if k not in state]
    if missing:
        raise ValueError(f"coco.pth lacks keypoint(s) {', '.join(missing)}")
    num_obj = read_obj().vertices_m.shape[0]
    vertex, weight, start = [], [], [0]
    for name in COCO_KEYPOINTS:
        w = np.asarray(state[name], dtype=np.float64).ravel()
        if w.shape[0] != num_obj:
            raise ValueError(f"coco.pth {name}: {w.shape[0]} weights, base.obj has {num_obj} vertices")
        if abs(w.sum() - 1.0) > 1e-3 or np.any(w < 0):
            raise ValueError(f"coco.pth {name}: weights must be >= 0 and sum to 1, sum {w.sum():.6f}")
        nz = np.flatnonzero(w)
        vertex.append(nz)
        weight.append(w[nz])
        start.append(start[-1] + nz.size)
    buf = io.BytesIO()
    np.savez_compressed(
        buf,
        names=np.array(COCO_KEYPOINTS),
        vertex=np.concatenate(vertex).astype(np.int32),
        weight=np.concatenate(weight),
        start=np.array(start, dtype=np.int64),
    )
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out, buf.getvalue())
    return out


@lru_cache(maxsize=2)
def _coco_obj_weights(npz: str) -> np.ndarray:
    """float[17, N] weights over base.obj's N vertices from the converted npz."""
    path = Path(npz)
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: the COCO-17 regressor is converted at set-up; run make (or python -m bench.body.keypoints {path})"
        )
    with np.load(path) as data:
        names, vertex, weight, start = (data[k] for k in ("names", "vertex", "weight", "start"))
    if tuple(str(n) for n in names) != COCO_KEYPOINTS:
        raise ValueError(f"{path}: keypoints are not COCO-17 in COCO order")
    out = np.zeros((len(COCO_KEYPOINTS), read_obj().vertices_m.shape[0]))
    rows = np.repeat(np.arange(len(COCO_KEYPOINTS)), np.diff(start))
    out[rows, vertex] = weight
    return out


def coco_weights(body: HumanBody, npz: str | Path | None = None) -> np.ndarray:
    """float[17, V]: COCO-17 regression weights over a `HumanBody`'s vertices (its kept base.obj
    vertices, `HumanBody.source_vertex`; each row sums to 1). ValueError if a keypoint puts
    weight on a vertex the body dropped."""
    full = _coco_obj_weights(str(npz or COCO_NPZ))
    kept = full[:, body.source_vertex]
    lost = 1.0 - kept.sum(axis=1)
    if np.any(np.abs(lost) > 1e-4):
        worst = int(np.argmax(np.abs(lost)))
        raise ValueError(f"COCO {COCO_KEYPOINTS[worst]}: {lost[worst]:.4f} of its weight lies on dropped vertices")
    return kept


def coco_keypoints_m(body: HumanBody, vertices_m: np.ndarray, npz: str | Path | None = None) -> np.ndarray:
    """float[F, 17, 3], m: COCO-17 keypoints (`COCO_KEYPOINTS` order) of skinned vertices
    float[F, V, 3] (or [V, 3] -> [17, 3]) of `body` (e.g. `HumanBody.pose_from_motion`'s)."""
    v = np.asarray(vertices_m, dtype=np.float64)
    w = coco_weights(body, npz)
    if v.shape[-2:] != (body.num_vertices, 3):
        raise ValueError(f"expected vertices [..., {body.num_vertices}, 3], got {v.shape}")
    return np.einsum("kv,...vi->...ki", w, v)


if __name__ == "__main__":  # set-up step (Makefile): python -m bench.body.keypoints OUT.npz
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else COCO_NPZ
    print(f"wrote {convert_coco(target)}: COCO-17 regressor from {coco_pth_path()}")
