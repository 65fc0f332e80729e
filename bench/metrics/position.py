"""Position metrics: MPJPE (world and root-aligned), PA-MPJPE, N-MPJPE, PCK3D and its AUC.

Definitions: docs/metrics.md#position-metrics.
"""

from __future__ import annotations

import numpy as np

from .base import MM, Workspace, group_mean, register

TOL_MM = 1e-9  # threshold comparisons: errors this close to a threshold count as within it


def root_positions(ws: Workspace, positions: np.ndarray) -> np.ndarray:
    """float[n, 1, 3]: the root (mid-hips, or joint 0 if there are no hips) of positions[n, J, 3]."""
    hips = [ws.joint_index("left_hip"), ws.joint_index("right_hip")]
    idx = hips if None not in hips else [0]
    return positions[:, idx].mean(axis=1, keepdims=True)


def root_aligned_components(ws: Workspace) -> tuple[np.ndarray, np.ndarray]:
    """(gt, pred) float[3, J, n] on valid frames, each relative to its own root, component layout (m)."""

    def fn():
        hips = [ws.joint_index("left_hip"), ws.joint_index("right_hip")]
        idx = hips if None not in hips else [0]
        gt, pred = ws.valid_components()
        # the root as root_positions computes it: the mean over the root joints
        return gt - gt[:, idx].mean(axis=1, keepdims=True), pred - pred[:, idx].mean(axis=1, keepdims=True)

    return ws.memo("root_aligned", fn)


#: einsum takes the plane-by-plane loop (the explicit sums' rounding) on C-contiguous [3, m] planes;
#: tiny planes may be coalesced into a reduction in another order, so they take the explicit sums.
_EINSUM_MIN = 256


def norm3(x: np.ndarray) -> np.ndarray:
    """float[...]: Euclidean norm over the first axis of x[3, ...] (component layout): one einsum
    pass accumulating x² + y², + z² (the same rounding as adding the squares plane by plane), sqrt
    in place."""
    if x.flags.c_contiguous and x.dtype == np.float64 and x[0].size >= _EINSUM_MIN:  # einsum adds the planes in order
        out = np.einsum("a...,a...->...", x, x)
    else:  # other layouts may reduce in another order: add the planes explicitly
        out = np.multiply(x[0], x[0])
        tmp = np.multiply(x[1], x[1])
        out += tmp
        np.multiply(x[2], x[2], out=tmp)
        out += tmp
    return np.sqrt(out, out=out)


def _dot3(x: np.ndarray, y: np.ndarray, spec: str = "a...,a...->...") -> np.ndarray:
    """Σ_a x[a] y[a] (a = the 3 components), accumulated plane by plane in order: one einsum pass
    for C-contiguous operands (checked bitwise against x[0] y[0] + x[1] y[1] + x[2] y[2]), the
    explicit sum otherwise. spec: the einsum of the contraction (y may be a [3] weight vector,
    "a...,a->...", or per-frame weights [3, n] against [3, J, n], "an,ajn->jn")."""
    if x.flags.c_contiguous and y.flags.c_contiguous and x.dtype == y.dtype == np.float64 and x[0].size >= _EINSUM_MIN:
        return np.einsum(spec, y, x) if spec == "an,ajn->jn" else np.einsum(spec, x, y)
    if spec == "a...,a->...":
        return x[0] * y[0] + x[1] * y[1] + x[2] * y[2]
    if spec == "an,ajn->jn":
        return y[0] * x[0] + y[1] * x[1] + y[2] * x[2]
    return x[0] * y[0] + x[1] * y[1] + x[2] * y[2]


def similarity_procrustes(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Per-frame similarity transform of ``source`` onto ``target`` (Umeyama), no reflections.

    source, target: float[n, J, 3]. Returns float[n, J, 3]: ``s R source + t`` with
    det(R) = +1 (the reflection fix: flip the weakest singular direction when the best
    orthogonal map would be a mirror), scale s > 0 and translation t minimising the
    squared distance to ``target``. Batched SVD over frames.
    """
    mu_s = source.mean(axis=1, keepdims=True)
    mu_t = target.mean(axis=1, keepdims=True)
    xs, xt = source - mu_s, target - mu_t
    cov = xt.transpose(0, 2, 1) @ xs  # [n, 3, 3] sum_j target_j source_j^T (matmul: ~7x einsum)
    u, d, vt = np.linalg.svd(cov)
    sign = np.sign(np.linalg.det(u) * np.linalg.det(vt))
    sign[sign == 0] = 1.0
    d[:, -1] *= sign  # singular values come sorted, so the last is the weakest direction
    u[:, :, -1] *= sign[:, None]
    rot = u @ vt  # [n, 3, 3], det +1
    var_s = np.einsum("nji,nji->n", xs, xs)
    scale = np.divide(d.sum(axis=1), var_s, out=np.ones_like(var_s), where=var_s > 0)
    return scale[:, None, None] * (xs @ rot.transpose(0, 2, 1)) + mu_t  # [n, J, 3]: R applied per joint


def procrustes_errors(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """float[n, J]: per-joint distance ‖s R source + t - target‖ after the per-frame similarity
    Procrustes fit (same fit as `similarity_procrustes`), in the inputs' unit.

    source, target: float[n, J, 3]. The rotation comes from Horn's quaternion method
    (`_rotation_horn`, proper by construction: the reflection case needs no fix, and the
    scale s = λ / Σ|x_s|² with λ = trace(Rᵀ cov) = d1 + d2 ± d3 is Umeyama's with the fix).
    Work is done in component layout [3, J, n] (long inner loops; [n, J, 3] broadcasts are
    several times slower). Frames whose top eigenvalue is nearly degenerate are redone by SVD.
    """
    if source.shape[0] == 0:
        return np.zeros(source.shape[:2])
    xs = np.ascontiguousarray(source.transpose(2, 1, 0))  # [3, J, n]
    xt = np.ascontiguousarray(target.transpose(2, 1, 0))
    return procrustes_errors_components(xs, xt).T


def procrustes_errors_components(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """`procrustes_errors` in component layout: source, target float[3, J, n]; returns float[J, n]."""
    n = source.shape[2]
    if n == 0:
        return np.zeros(source.shape[1:])
    mu_s = source.mean(axis=1)  # [3, n]
    mu_t = target.mean(axis=1)
    xs = source - mu_s[:, None]
    xt = target - mu_t[:, None]
    cov = np.empty((3, 3, n))
    for a in range(3):
        for b in range(3):
            cov[a, b] = np.einsum("jn,jn->n", xt[a], xs[b])
    rot, lam, ok = _rotation_horn(cov)
    var_s = np.einsum("ajn,ajn->n", xs, xs)
    scale = np.divide(lam, var_s, out=np.ones_like(var_s), where=var_s > 0)
    sq = np.zeros(xs.shape[1:])
    for a in range(3):  # d = s (R x_s)_a - x_t,a, accumulated in place (same operations, fewer temporaries)
        d = _dot3(xs, np.ascontiguousarray(rot[a]), "an,ajn->jn")  # rot[a, 0] xs[0] + rot[a, 1] xs[1] + ...
        d *= scale
        d -= xt[a]
        d *= d
        sq += d
    err = np.sqrt(sq, out=sq)  # [J, n]
    if not ok.all():
        bad = ~ok
        src, tgt = source[:, :, bad].transpose(2, 1, 0), target[:, :, bad].transpose(2, 1, 0)
        err[:, bad] = _norm(similarity_procrustes(src, tgt) - tgt).T
    return err


def _norm(x: np.ndarray) -> np.ndarray:
    """float[...]: Euclidean norm over the last axis of x[..., 3] (sqrt of an einsum: ~3x np.linalg.norm)."""
    return np.sqrt(np.einsum("...i,...i->...", x, x))


def _rotation_horn(cov):
    """Optimal proper rotations for covariances ``cov[3, 3, n]`` (cov[a, b] = Σ_j t_ja s_jb) (Horn / QCP).

    The rotation R maximising trace(Rᵀ cov) is that of the unit quaternion q spanning the top
    eigenvector of Horn's symmetric, traceless 4x4 key matrix N(cov); the top eigenvalue λ is
    the maximum itself (= d1 + d2 ± d3, the reflection-fixed singular value sum). λ is the
    largest root of det(N - λI) = λ⁴ + c2 λ² + c1 λ + c0 (c2 = -2‖cov‖², c1 = -8 det cov,
    c0 = det N), found by Newton from an upper bound (monotone from above); q is a column of
    adj(N - λI) (rank 3 there: adj = p'(λ)·q qᵀ-like, so its largest diagonal column is best
    conditioned). Vectorised over frames as [4, 4, n] component arrays.

    Returns (rot[3, 3, n], lam[n], ok[n]): ok is False where the top eigenvalue is (nearly)
    degenerate, i.e. the rotation is ill-conditioned; callers redo those frames by SVD.
    """
    S = cov
    (sxx, sxy, sxz), (syx, syy, syz), (szx, szy, szz) = S[0], S[1], S[2]
    n = cov.shape[2]
    a = np.empty((4, 4, n))
    a[0, 0] = sxx + syy + szz
    a[1, 1] = sxx - syy - szz
    a[2, 2] = -sxx + syy - szz
    a[3, 3] = -sxx - syy + szz
    a[0, 1] = a[1, 0] = syz - szy
    a[0, 2] = a[2, 0] = szx - sxz
    a[0, 3] = a[3, 0] = sxy - syx
    a[1, 2] = a[2, 1] = sxy + syx
    a[1, 3] = a[3, 1] = szx + sxz
    a[2, 3] = a[3, 2] = syz + szy
    fro2 = np.einsum("abn,abn->n", S, S)
    c2 = -2.0 * fro2
    c1 = -8.0 * (sxx * (syy * szz - syz * szy) - sxy * (syx * szz - syz * szx) + sxz * (syx * szy - syy * szx))
    c0 = _det4(a)
    lam = np.sqrt(3.0 * fro2)  # λ = d1 + d2 ± d3 <= sqrt(3 (d1² + d2² + d3²)): an upper bound
    for _ in range(100):
        lam2 = lam * lam
        p = (lam2 + c2) * lam2 + c1 * lam + c0
        dp = (4.0 * lam2 + 2.0 * c2) * lam + c1
        step = np.divide(p, dp, out=np.zeros_like(p), where=dp != 0)
        lam = lam - step
        if not np.any(np.abs(step) > 1e-15 * lam):
            break
    for i in range(4):
        a[i, i] -= lam
    adj = _adj4_columns(a)  # [4 (column), 4 (entry), n]
    diag = np.abs(np.einsum("iin->in", adj))
    best = np.argmax(diag, axis=0)
    q = np.take_along_axis(adj, best[None, None, :], axis=0)[0]  # [4, n]
    qn = np.sqrt(np.einsum("in,in->n", q, q))
    # conditioning: p'(λ) = Π_{others}(λ - λ_i); relative gap to the second root
    dp = np.abs((4.0 * lam * lam + 2.0 * c2) * lam + c1)
    scale = np.maximum(np.sqrt(fro2), 1e-300)
    ok = (dp > 1e-6 * scale**3) & (qn > 0) & np.isfinite(qn)
    q = q / np.where(qn > 0, qn, 1.0)
    w, x, y, z = q
    # the quaternion of N(cov) rotates target onto source; R (source onto target) is its transpose
    rot = np.empty((3, 3, n))
    rot[0, 0] = w * w + x * x - y * y - z * z
    rot[1, 0] = 2.0 * (x * y - w * z)
    rot[2, 0] = 2.0 * (x * z + w * y)
    rot[0, 1] = 2.0 * (x * y + w * z)
    rot[1, 1] = w * w - x * x + y * y - z * z
    rot[2, 1] = 2.0 * (y * z - w * x)
    rot[0, 2] = 2.0 * (x * z - w * y)
    rot[1, 2] = 2.0 * (y * z + w * x)
    rot[2, 2] = w * w - x * x - y * y + z * z
    return rot, lam, ok


def _minors(a):
    s0 = a[0, 0] * a[1, 1] - a[1, 0] * a[0, 1]
    s1 = a[0, 0] * a[1, 2] - a[1, 0] * a[0, 2]
    s2 = a[0, 0] * a[1, 3] - a[1, 0] * a[0, 3]
    s3 = a[0, 1] * a[1, 2] - a[1, 1] * a[0, 2]
    s4 = a[0, 1] * a[1, 3] - a[1, 1] * a[0, 3]
    s5 = a[0, 2] * a[1, 3] - a[1, 2] * a[0, 3]
    c5 = a[2, 2] * a[3, 3] - a[3, 2] * a[2, 3]
    c4 = a[2, 1] * a[3, 3] - a[3, 1] * a[2, 3]
    c3 = a[2, 1] * a[3, 2] - a[3, 1] * a[2, 2]
    c2 = a[2, 0] * a[3, 3] - a[3, 0] * a[2, 3]
    c1 = a[2, 0] * a[3, 2] - a[3, 0] * a[2, 2]
    c0 = a[2, 0] * a[3, 1] - a[3, 0] * a[2, 1]
    return (s0, s1, s2, s3, s4, s5), (c0, c1, c2, c3, c4, c5)


def _det4(a):
    (s0, s1, s2, s3, s4, s5), (c0, c1, c2, c3, c4, c5) = _minors(a)
    return s0 * c5 - s1 * c4 + s2 * c3 + s3 * c2 - s4 * c1 + s5 * c0


def _adj4_columns(a):
    """adj(a) for a symmetric [4, 4, n] stack: out[k] = column k (= row k by symmetry)."""
    (s0, s1, s2, s3, s4, s5), (c0, c1, c2, c3, c4, c5) = _minors(a)
    b = np.empty((4, 4) + a.shape[2:])
    b[0, 0] = a[1, 1] * c5 - a[1, 2] * c4 + a[1, 3] * c3
    b[0, 1] = -a[0, 1] * c5 + a[0, 2] * c4 - a[0, 3] * c3
    b[0, 2] = a[3, 1] * s5 - a[3, 2] * s4 + a[3, 3] * s3
    b[0, 3] = -a[2, 1] * s5 + a[2, 2] * s4 - a[2, 3] * s3
    b[1, 0] = -a[1, 0] * c5 + a[1, 2] * c2 - a[1, 3] * c1
    b[1, 1] = a[0, 0] * c5 - a[0, 2] * c2 + a[0, 3] * c1
    b[1, 2] = -a[3, 0] * s5 + a[3, 2] * s2 - a[3, 3] * s1
    b[1, 3] = a[2, 0] * s5 - a[2, 2] * s2 + a[2, 3] * s1
    b[2, 0] = a[1, 0] * c4 - a[1, 1] * c2 + a[1, 3] * c0
    b[2, 1] = -a[0, 0] * c4 + a[0, 1] * c2 - a[0, 3] * c0
    b[2, 2] = a[3, 0] * s4 - a[3, 1] * s2 + a[3, 3] * s0
    b[2, 3] = -a[2, 0] * s4 + a[2, 1] * s2 - a[2, 3] * s0
    b[3, 0] = -a[1, 0] * c3 + a[1, 1] * c1 - a[1, 2] * c0
    b[3, 1] = a[0, 0] * c3 - a[0, 1] * c1 + a[0, 2] * c0
    b[3, 2] = -a[3, 0] * s3 + a[3, 1] * s1 - a[3, 2] * s0
    b[3, 3] = a[2, 0] * s3 - a[2, 1] * s1 + a[2, 2] * s0
    return b  # b[i, j] = inverse row i col j times det; symmetric input -> symmetric adj


def _per_joint(ws: Workspace, key: str, errors_fn):
    """Memoised per-joint sums of a per-(frame, joint) error [n, J] and the frame count n."""

    def fn():
        err = errors_fn()
        return err.sum(axis=0), err.shape[0]

    return ws.memo(key, fn)


def _mean_mm(ws: Workspace, key: str, errors_fn, joints: np.ndarray) -> float:
    sums, n = _per_joint(ws, key, errors_fn)
    return MM * group_mean(sums, n, joints)


@register("mpjpe", "mm", family="position", description="mean per-joint position error in world coordinates, mm")
def mpjpe(ws: Workspace, joints: np.ndarray) -> float:
    def err():
        return norm3(ws.valid_error_components()).T  # [n, J]

    return _mean_mm(ws, "mpjpe", err, joints)


@register(
    "mpjpe_answered",
    "mm",
    family="position",
    description="MPJPE over the answered frames only (failed frames left out: the raw number, "
    "shown beside coverage), mm",
)
def mpjpe_answered(ws: Workspace, joints: np.ndarray) -> float:
    keep = ws.answered & ws.gt_finite
    if np.array_equal(keep, ws.valid):  # nothing held: the frames MPJPE scores
        return mpjpe(ws, joints)

    def err():
        return _norm(ws.raw_pred[keep] - ws.gt[keep])  # [n, J]

    return _mean_mm(ws, "mpjpe_answered", err, joints)


def root_errors(ws: Workspace) -> np.ndarray:
    """float[n, J]: root-aligned per-joint error on valid frames, metres (a view of a [J, n] array)."""

    def fn():
        gt, pred = root_aligned_components(ws)
        return norm3(pred - gt).T

    return ws.memo("root_errors", fn)


@register("mpjpe_root", "mm", family="position", description="MPJPE after aligning the roots (mid-hips) per frame, mm")
def mpjpe_root(ws: Workspace, joints: np.ndarray) -> float:
    return _mean_mm(ws, "mpjpe_root_sums", lambda: root_errors(ws), joints)


@register(
    "pa_mpjpe",
    "mm",
    family="position",
    description="MPJPE after per-frame similarity Procrustes (rotation, scale, translation; no mirror), mm",
)
def pa_mpjpe(ws: Workspace, joints: np.ndarray) -> float:
    def err():
        gt, pred = ws.valid_components()
        return procrustes_errors_components(pred, gt).T

    return _mean_mm(ws, "pa_mpjpe", err, joints)


@register(
    "n_mpjpe",
    "mm",
    family="position",
    description="MPJPE after root alignment and the per-frame least-squares scale, mm",
)
def n_mpjpe(ws: Workspace, joints: np.ndarray) -> float:
    def err():
        gt, pred = root_aligned_components(ws)
        num = np.einsum("ajn,ajn->n", pred, gt)
        den = np.einsum("ajn,ajn->n", pred, pred)
        scale = np.divide(num, den, out=np.ones_like(num), where=den > 0)
        return norm3(scale * pred - gt).T

    return _mean_mm(ws, "n_mpjpe", err, joints)


def count_below(thresholds: np.ndarray, values: np.ndarray) -> np.ndarray:
    """int[...]: how many of the evenly spaced, increasing ``thresholds`` lie strictly below each
    value, i.e. ``np.searchsorted(thresholds, values, side="left")``, exactly, without a search:
    the arithmetic estimate ceil((v - t0) / step) is off by at most one where v is within
    rounding of a threshold, and one comparison each way against the thresholds fixes that."""
    steps = len(thresholds)
    if steps < 2:
        return np.searchsorted(thresholds, values, side="left")
    step = (thresholds[-1] - thresholds[0]) / (steps - 1)
    k = np.ceil((values - thresholds[0]) / step)
    np.clip(k, 0, steps, out=k)
    k = k.astype(np.int64)
    k -= (k > 0) & (thresholds[np.maximum(k - 1, 0)] >= values)  # estimate one too high
    k += (k < steps) & (thresholds[np.minimum(k, steps - 1)] < values)  # estimate one too low
    return k


@register(
    "pck3d_150",
    "%",
    family="position",
    higher_is_better=True,
    description="share of root-aligned joints within the PCK threshold (150 mm), %",
)
def pck3d(ws: Workspace, joints: np.ndarray) -> float:
    def err():
        # tolerance: an exact match computed as pred - root - (gt - root) is ~1e-16 m, not 0
        return (root_errors(ws) * MM <= ws.settings.pck_threshold_mm + TOL_MM).astype(np.float64)

    sums, n = _per_joint(ws, "pck3d", err)
    return 100.0 * group_mean(sums, n, joints)


@register(
    "auc_pck3d",
    "%",
    family="position",
    higher_is_better=True,
    description="area under the PCK3D curve over 0-150 mm (31 thresholds), %",
)
def auc_pck3d(ws: Workspace, joints: np.ndarray) -> float:
    def err():
        s = ws.settings
        thresholds = np.linspace(0.0, s.auc_max_mm, s.auc_steps)
        # mean over thresholds of [err <= thr] = share of thresholds at or above the error
        above = s.auc_steps - count_below(thresholds, root_errors(ws) * MM - TOL_MM)
        return above / s.auc_steps

    sums, n = _per_joint(ws, "auc_pck3d", err)
    return 100.0 * group_mean(sums, n, joints)
