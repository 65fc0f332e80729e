"""The metric registry, the evaluation context and the shared per-evaluation workspace.

A metric is a declaration (name, unit, direction, needs, groups) plus a function of a `Workspace`; one
failed-frame policy holds for every score (the last answered pose is held and scored).
Definitions: docs/metrics.md#the-registry-a-declaration-plus-a-function and
docs/metrics.md#failed-frames-one-policy-for-every-score.
"""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bench.cores import usable_cores
from bench.motion.canonical import CANONICAL_JOINTS, CANONICAL_PARENTS, FOOT_JOINTS, JOINT_GROUPS
from bench.motion.glitches import excluded_frames, glitch_frames, repaired
from bench.motion.series import true_runs

#: Millimetres per metre: positions are metres, the position metrics report millimetres.
MM = 1000.0
#: Inputs a metric may declare it needs.
NEEDS = frozenset({"fps", "contacts", "cameras", "observations"})
ALL_GROUPS: tuple[str, ...] = ("all", "torso", "legs", "arms")


@dataclass(frozen=True)
class MetricSettings:
    """Thresholds and filter settings; every one physical (Hz, m/s, mm, degrees), none per frame.

    drift_cutoff_hz: upper edge of the drift band (low band), Hz.
    jitter_cutoff_hz: lower edge of the jitter band (high band) = upper edge of the
        wobble band, Hz.
    foot_slide_cutoff_hz: low-pass applied to foot trajectories before foot-slide speeds,
        Hz: a slide is sustained over a stance (0.2-1 s), a tremble is jitter.
    filter_order: Butterworth order of each low-pass (applied forward and backward by
        ``sosfiltfilt``, so the effective order is twice this). 6, because a 3 Hz wobble is
        only an octave below the 6 Hz edge: order 4 lets 6 % of its amplitude into jitter,
        order 6 1.6 %.
    pop_min_jump_m: a frame step of a joint is a pop when its error jump ‖Δe‖ stands out from
        the five steps around it by more than this, m, and (``pop_spread_factor``) exceeds that
        many times the median error step over ``pop_spread_window_s`` around it (see
        `bench.metrics.temporal`): physical sizes, so the count does not depend on the frame rate.
    lag_max_s: the largest delay `lag_ms` looks for (either way), s.
    follow_taps: taps on each side of the zero-phase kernel that models, per band, the part of
        the prediction that follows the truth (see `bench.metrics.temporal`); 0 leaves a single
        gain α per joint and run.
    follow_wobble_tap_hz: the wobble-band kernel's taps are ``1 / follow_wobble_tap_hz`` s
        apart (rounded to whole frames, at least one): its response then repeats every
        16 Hz, clear of the band's 6 Hz edge and its filter skirt, and the kernel spans
        ±follow_taps / 16 s. The jitter band reaches Nyquist, so its taps are one frame apart.
    fork_angle_deg: a bone is a wrong fork when its depth sign is flipped *and* its
        direction is off by more than this angle, degrees.
    pck_threshold_mm: PCK3D threshold, mm. auc_max_mm, auc_steps: AUC thresholds
        ``linspace(0, auc_max_mm, auc_steps)``.
    band_identity_tolerance: allowed relative mismatch of drift² + wobble² + jitter²
        against the total mean squared error (asserted on every evaluation).
    """

    drift_cutoff_hz: float = 1.0
    jitter_cutoff_hz: float = 6.0
    filter_order: int = 6
    foot_slide_cutoff_hz: float = 2.0
    pop_min_jump_m: float = 0.03
    pop_spread_factor: float = 6.0
    pop_spread_window_s: float = 0.5
    lag_max_s: float = 0.25
    follow_taps: int = 4
    follow_wobble_tap_hz: float = 16.0
    fork_angle_deg: float = 30.0
    pck_threshold_mm: float = 150.0
    auc_max_mm: float = 150.0
    auc_steps: int = 31
    band_identity_tolerance: float = 0.03

    def __post_init__(self):
        if not 0 < self.drift_cutoff_hz < self.jitter_cutoff_hz:
            raise ValueError(
                f"need 0 < drift_cutoff_hz < jitter_cutoff_hz, got {self.drift_cutoff_hz}, {self.jitter_cutoff_hz}"
            )
        if self.filter_order < 1 or self.pop_min_jump_m <= 0 or self.pop_spread_window_s <= 0 or self.auc_steps < 2:
            raise ValueError(
                "filter_order >= 1, pop_min_jump_m > 0, pop_spread_window_s > 0 and auc_steps >= 2 are required"
            )
        if self.pop_spread_factor < 0 or not self.lag_max_s >= 0:
            raise ValueError("pop_spread_factor >= 0 and lag_max_s >= 0 are required")
        if self.follow_taps < 0 or not self.follow_wobble_tap_hz > 0:
            raise ValueError("follow_taps >= 0 and follow_wobble_tap_hz > 0 are required")


@dataclass(frozen=True)
class MetricContext:
    """What metrics may know besides gt and pred.

    fps: evaluation frame rate, frames/s (needed by every temporal metric).
    joint_names: J names of the joint axis (default: the canonical 18).
    bones: int[B, 2] (parent, child) joint indices; default from the canonical tree
        (or none for a non-canonical joint set).
    groups: group name -> joint indices; default ``JOINT_GROUPS`` for the canonical
        joints, ``{"all": every joint}`` otherwise.
    contacts: bool[F, K] ground-truth contact per foot joint and frame (or a
        ``FootContacts`` with ``.contact``), aligned with ``foot_joints``.
    foot_joints: K joint names the contact columns refer to (default FOOT_JOINTS).
    cameras: sequence of C cameras, duck-typed: ``.R`` float[3, 3], ``.t`` float[3]
        (OpenCV world→camera, ``x_cam = R @ x + t``), ``.project(points[..., 3]) -> uv[..., 2]`` px.
    observations: duck-typed: ``.uv_px`` float[F, C, J, 2] (NaN = not seen), ``.d_px``
        float[F, C, J], ``.confidence`` float[F, C, J]; camera axis aligned with ``cameras``.
    settings: thresholds and filter settings.
    """

    fps: float | None = None
    joint_names: tuple[str, ...] = CANONICAL_JOINTS
    bones: np.ndarray | None = None
    groups: Mapping[str, Sequence[int]] | None = None
    contacts: Any = None
    foot_joints: tuple[str, ...] = FOOT_JOINTS
    cameras: Sequence[Any] | None = None
    observations: Any = None
    settings: MetricSettings = field(default_factory=MetricSettings)

    def __post_init__(self):
        names = tuple(self.joint_names)
        object.__setattr__(self, "joint_names", names)
        if self.fps is not None and not (np.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps must be positive, got {self.fps}")
        if self.bones is None:
            bones = (
                np.stack([CANONICAL_PARENTS[1:], np.arange(1, len(names))], axis=1)
                if names == CANONICAL_JOINTS
                else np.zeros((0, 2), dtype=np.int64)
            )
        else:
            bones = np.asarray(self.bones, dtype=np.int64).reshape(-1, 2)
        object.__setattr__(self, "bones", bones)
        if self.groups is None:
            groups = JOINT_GROUPS if names == CANONICAL_JOINTS else {"all": tuple(range(len(names)))}
        else:
            groups = self.groups
        object.__setattr__(self, "groups", {k: tuple(int(i) for i in v) for k, v in groups.items()})
        if self.contacts is not None:
            contact = getattr(self.contacts, "contact", self.contacts)
            object.__setattr__(self, "contacts", np.asarray(contact, dtype=bool))

    @classmethod
    def for_motion(
        cls, gt_motion, cameras=None, observations=None, settings: MetricSettings | None = None, contacts=None
    ) -> MetricContext:
        """Context for a ground-truth `Motion` on the canonical skeleton: its fps, bones and
        foot contacts (``bench.motion.contacts.foot_contacts`` unless ``contacts`` is given)."""
        from bench.motion.contacts import foot_contacts

        if contacts is None and gt_motion.skeleton.joint_names == CANONICAL_JOINTS:
            contacts = foot_contacts(gt_motion).contact
        return cls(
            fps=float(gt_motion.fps),
            joint_names=gt_motion.skeleton.joint_names,
            bones=gt_motion.skeleton.bones,
            contacts=contacts,
            cameras=cameras,
            observations=observations,
            settings=settings or MetricSettings(),
        )

    def available(self) -> frozenset[str]:
        """The declared needs this context can satisfy."""
        have = set()
        if self.fps is not None:
            have.add("fps")
        if self.contacts is not None:
            have.add("contacts")
        if self.cameras is not None and len(self.cameras) > 0:
            have.add("cameras")
        if self.observations is not None:
            have.add("observations")
        return frozenset(have)


@dataclass(frozen=True)
class Score:
    """One value per (metric, joint group), in the metric's unit.

    detail: extra facts for reports, e.g. the frame and joint of the largest pop.
    """

    metric: str
    group: str
    value: float
    unit: str
    higher_is_better: bool
    detail: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Metric:
    """A registered metric: its declaration and ``compute(ws, joints) -> value | (value, detail)``."""

    name: str
    unit: str
    higher_is_better: bool
    needs: frozenset[str]
    groups: tuple[str, ...]
    family: str
    description: str
    compute: Callable[[Workspace, np.ndarray], Any]

    def __call__(self, gt: np.ndarray, pred: np.ndarray, context: MetricContext, group: str = "all") -> Score:
        """Score this one metric on one group (a fresh workspace; `evaluate` shares one)."""
        return _score(self, Workspace(gt, pred, context), group)


REGISTRY: dict[str, Metric] = {}


def register(
    name: str,
    unit: str,
    *,
    family: str,
    higher_is_better: bool = False,
    needs: Iterable[str] = (),
    groups: tuple[str, ...] = ALL_GROUPS,
    description: str = "",
):
    """Decorator registering ``compute(ws, joints)`` as metric ``name``."""
    needs = frozenset(needs)
    if not needs <= NEEDS:
        raise ValueError(f"{name}: unknown needs {sorted(needs - NEEDS)}")

    def wrap(fn):
        if name in REGISTRY:
            raise ValueError(f"metric {name!r} registered twice")
        REGISTRY[name] = Metric(
            name,
            unit,
            higher_is_better,
            needs,
            groups,
            family,
            description or (fn.__doc__ or "").strip().split("\n")[0],
            fn,
        )
        return fn

    return wrap


class Workspace:
    """One evaluation's inputs and its shared, lazily computed intermediates.

    gt: float[F, J, 3] metres. raw_pred: the prediction as given (NaN rows = failed frames);
    pred: the prediction as scored, failed frames holding the last answered pose
    (`hold_failed_frames`; the module notes give the policy). answered: bool[F] (every joint
    of raw_pred finite); gt_finite: bool[F] (every joint of gt finite); valid: bool[F], the
    scored frames (gt finite and pred finite after the hold: all gt-finite frames once the
    method answered any frame, none otherwise).
    ``memo(key, fn)`` caches a quantity several metrics use (computed once per evaluation,
    also when metrics run in several threads: one lock per key, so a thread that needs a
    quantity another is computing waits for it instead of computing it again).
    """

    def __init__(self, gt: np.ndarray, pred: np.ndarray, context: MetricContext):
        gt = np.asarray(gt, dtype=np.float64)
        pred = np.asarray(pred, dtype=np.float64)
        if gt.ndim != 3 or gt.shape[-1] != 3 or gt.shape != pred.shape:
            raise ValueError(f"gt {gt.shape} and pred {pred.shape} must both be [F, J, 3]")
        if gt.shape[1] != len(context.joint_names):
            raise ValueError(f"{gt.shape[1]} joints but the context names {len(context.joint_names)}")
        if context.contacts is not None and context.contacts.shape != (gt.shape[0], len(context.foot_joints)):
            raise ValueError(
                f"contacts {context.contacts.shape} do not match [{gt.shape[0]}, "
                f"{len(context.foot_joints)}] (frames, foot joints)"
            )
        self.answered = np.isfinite(pred).all(axis=(1, 2))  # bool[F]
        self.gt, self.raw_pred, self.ctx = gt, pred, context
        self.pred = hold_failed_frames(pred, self.answered)
        self.settings = context.settings
        self.fps = context.fps
        self.gt_finite = np.isfinite(gt).all(axis=(1, 2))  # bool[F]
        self.valid = self.gt_finite & bool(self.answered.any())
        #: float[F, J, 3]: the truth a delayed copy of it is drawn from (`bench.metrics.temporal`):
        #: gt, or for the `temporal` view the whole truth with its glitches repaired.
        self.delay_source = gt
        self._memo: dict[str, Any] = {}
        self._locks: dict[str, threading.Lock] = {}
        self._locks_guard = threading.Lock()

    @property
    def num_frames(self) -> int:
        return self.gt.shape[0]

    def memo(self, key: str, fn: Callable[[], Any]) -> Any:
        try:
            return self._memo[key]
        except KeyError:
            pass
        with self._locks_guard:
            lock = self._locks.setdefault(key, threading.Lock())
        # memos depend on each other as a DAG (fn may call memo for *other* keys only), so
        # holding one key's lock while waiting for another's cannot deadlock
        with lock:
            if key not in self._memo:
                self._memo[key] = fn()
        return self._memo[key]

    def temporal(self) -> Workspace:
        """The workspace the temporal families score (`TEMPORAL_FAMILIES`): this one with the
        truth's one-frame glitches (`bench.motion.glitches`) and one frame either side left out
        (their truth set to NaN, so they split the valid runs), or this one when the truth has none.
        A prediction that repairs a glitch of the truth is not charged for it."""

        def fn():
            if self.fps is None:
                return self
            out = excluded_frames(self.gt)
            if not out.any():
                return self
            gt = self.gt.copy()
            gt[out] = np.nan
            view = Workspace(gt, self.raw_pred, self.ctx)
            view.delay_source = repaired(self.gt)  # a delay reaches across the left-out frames
            return view

        return self.memo("temporal", fn)

    def glitch_frames(self) -> np.ndarray:
        """int[G]: the truth's glitch frames (`bench.motion.glitches.glitch_frames`)."""
        return self.memo("glitch_frames", lambda: glitch_frames(self.gt))

    def joint_index(self, name: str) -> int | None:
        try:
            return self.ctx.joint_names.index(name)
        except ValueError:
            return None

    def window_valid(self, width: int) -> np.ndarray:
        """bool[F - width + 1]: windows of ``width`` consecutive frames that are all valid."""

        def fn():
            f = self.num_frames
            if f < width:
                return np.zeros(0, dtype=bool)
            ok = self.valid[: f - width + 1].copy()
            for k in range(1, width):  # width <= 4: a loop over window offsets, not frames
                ok &= self.valid[k : f - width + 1 + k]
            return ok

        return self.memo(f"window{width}", fn)

    def runs(self) -> list[tuple[int, int]]:
        """Maximal runs of consecutive valid frames as (start, stop) half-open ranges."""

        def fn():
            starts, stops = true_runs(self.valid)
            return list(zip(starts.tolist(), stops.tolist()))

        return self.memo("runs", fn)

    def errors(self) -> np.ndarray:
        """float[F, J, 3]: e = pred - gt on every frame (NaN rows on invalid frames), m."""
        return self.memo("errors", lambda: self.pred - self.gt)

    def valid_components(self) -> tuple[np.ndarray, np.ndarray]:
        """(gt, pred) float[3, J, n] on valid frames in component layout (axis, joint, frame), C-contiguous, m.

        Per-(frame, joint) arithmetic on the [J, n] component planes runs on long contiguous
        loops over frames; the same on [n, J, 3] broadcasts over a length-3 inner axis is several
        times slower. ``x.transpose(2, 1, 0)`` is the [n, J, 3] view."""

        def fn():  # transposing copies of the valid runs straight into the output (no intermediate)
            j, n = self.gt.shape[1], int(self.valid.sum())
            out = np.empty((2, 3, j, n))
            at = 0
            for start, stop in self.runs():  # a loop over valid runs
                out[0, :, :, at : at + stop - start] = self.gt[start:stop].transpose(2, 1, 0)
                out[1, :, :, at : at + stop - start] = self.pred[start:stop].transpose(2, 1, 0)
                at += stop - start
            return out[0], out[1]

        return self.memo("valid_components", fn)

    def valid_frames(self) -> np.ndarray:
        """int[n]: the frame index of each valid frame (the frame axis of the valid_* arrays)."""
        return self.memo("valid_frames", lambda: np.flatnonzero(self.valid))

    def valid_windows(self, width: int) -> np.ndarray:
        """bool[n - width + 1]: windows of ``width`` consecutive *valid* frames that are consecutive
        frames, i.e. `window_valid` in the valid frames' numbering (the same windows, in order)."""

        def fn():
            frames = self.valid_frames()
            if len(frames) < width:
                return np.zeros(0, dtype=bool)
            return frames[width - 1 :] - frames[: len(frames) - width + 1] == width - 1

        return self.memo(f"valid_windows{width}", fn)

    def valid_error_components(self) -> np.ndarray:
        """float[3, J, n]: e = pred - gt on valid frames only, component layout (time last), C-contiguous, m."""

        def fn():
            gt, pred = self.valid_components()
            return pred - gt

        return self.memo("valid_error_components", fn)

    def bones_in(self, joints: np.ndarray) -> np.ndarray:
        """Indices of the bones whose child joint is in ``joints`` (a bone belongs to its child's group)."""
        return np.flatnonzero(np.isin(self.ctx.bones[:, 1], joints))


def hold_failed_frames(pred: np.ndarray, answered: np.ndarray) -> np.ndarray:
    """float[F, J, 3]: pred with every failed frame (``~answered``) replaced by the last answered
    pose before it, or by the first answered pose for frames before the first answer — what an
    animation shows. pred itself when every frame (or no frame) is answered; no copy then."""
    if answered.all() or not answered.any():
        return pred
    frames = np.arange(answered.shape[0])
    source = np.maximum.accumulate(np.where(answered, frames, -1))  # last answered frame at or before each
    source[source < 0] = int(np.argmax(answered))  # before the first answer: the first answered pose
    return pred[source]


def group_mean(per_item_sum: np.ndarray, per_item_count: np.ndarray | int, items: np.ndarray) -> float:
    """Mean over the selected items from per-item sums and counts (NaN when nothing was counted)."""
    total = float(np.sum(per_item_sum[items]))
    count = float(np.sum(per_item_count[items]) if np.ndim(per_item_count) else per_item_count * len(items))
    return total / count if count > 0 else float("nan")


#: Metric families scored without the truth's glitch frames (`Workspace.temporal`).
TEMPORAL_FAMILIES = frozenset({"temporal", "bands", "contact"})


def _score(metric: Metric, ws: Workspace, group: str) -> Score:
    joints = np.asarray(ws.ctx.groups[group], dtype=np.int64)
    if metric.family in TEMPORAL_FAMILIES:
        ws = ws.temporal()
    out = metric.compute(ws, joints)
    value, detail = out if isinstance(out, tuple) else (out, {})
    return Score(metric.name, group, float(value), metric.unit, metric.higher_is_better, dict(detail))


def resolve_metrics(names: Iterable[str] | None, context: MetricContext) -> list[Metric]:
    """The metrics to run: all whose needs the context meets (names=None), or exactly ``names``
    (raising ValueError for an unknown name or an unmet need)."""
    have = context.available()
    if names is None:
        return [m for m in REGISTRY.values() if m.needs <= have]
    chosen = []
    for name in names:
        if name not in REGISTRY:
            raise ValueError(f"unknown metric {name!r}; registered: {', '.join(REGISTRY)}")
        metric = REGISTRY[name]
        if not metric.needs <= have:
            raise ValueError(
                f"metric {name!r} needs {', '.join(sorted(metric.needs - have))}, which the context does not provide"
            )
        chosen.append(metric)
    return chosen


#: Environment variable that sets `evaluate`'s default thread count (e.g. 1 inside a pool of
#: worker processes, which are already parallel).
THREADS_ENV = "MOCAPBENCH_METRIC_THREADS"


def default_threads() -> int:
    """`evaluate`'s thread count when none is given: $MOCAPBENCH_METRIC_THREADS, else 1 on a Dask
    worker (its tasks already fill its threads), else the CPUs this process may use, at most 4."""
    value = os.environ.get(THREADS_ENV, "").strip()
    if value:
        try:
            return max(1, int(value))
        except ValueError:
            raise ValueError(f"${THREADS_ENV} must be a whole number of threads, got {value!r}") from None
    distributed = sys.modules.get("distributed")  # a Dask worker has imported it; nobody else need pay for that
    if distributed is not None:
        try:
            distributed.get_worker()
            return 1
        except ValueError:  # not inside a worker
            pass
    cpus = usable_cores()
    return max(1, min(cpus, 4))


#: Rough relative cost of a metric family on the `bench.metrics.perf` workload (the band filters and
#: their split dominate): threads start the costly families first. Only the schedule depends on it.
FAMILY_COST = {"bands": 4.0, "position": 2.0, "ambiguity": 2.0, "temporal": 1.5, "contact": 1.0, "skeleton": 1.0}


def evaluate(
    gt: np.ndarray,
    pred: np.ndarray,
    context: MetricContext,
    metrics: Iterable[str] | None = None,
    threads: int | None = None,
) -> list[Score]:
    """Score a prediction against ground truth.

    gt, pred: float[F, J, 3] world positions, metres (pred NaN rows = failed frames).
    context: fps, contacts, cameras/observations, joint names/bones/groups, settings.
    metrics: names to run; None runs every registered metric whose needs are met.
    threads: metric families (position, temporal, ...) run concurrently on this many threads
        (default `default_threads`): the work is long numpy loops and scipy's filter kernel,
        which release the GIL. Every value is computed by the same code either way, so the
        scores do not depend on it (tested).
    Returns one `Score` per (metric, group) for the groups the metric declares and the
    context defines, in registry order.
    """
    ws = Workspace(gt, pred, context)
    chosen = resolve_metrics(metrics, context)
    families: dict[str, list[Metric]] = {}
    for metric in chosen:
        families.setdefault(metric.family, []).append(metric)
    threads = default_threads() if threads is None else int(threads)

    def run_family(members: list[Metric]) -> dict[str, list[Score]]:
        return {m.name: [_score(m, ws, g) for g in m.groups if g in context.groups] for m in members}

    if threads <= 1 or len(families) < 2:
        done = [run_family(members) for members in families.values()]
    else:  # the longest families first, so that the last to start is a short one
        order = sorted(families, key=lambda name: -FAMILY_COST.get(name, 1.0))
        with ThreadPoolExecutor(max_workers=min(threads, len(families)), thread_name_prefix="metrics") as pool:
            done = [f.result() for f in [pool.submit(run_family, families[name]) for name in order]]
    by_metric = {name: scores for part in done for name, scores in part.items()}
    return [s for metric in chosen for s in by_metric[metric.name]]


def scores_table(scores: Iterable[Score]):
    """Scores as a pandas DataFrame (metric, group, value, unit, higher_is_better, detail)."""
    import pandas as pd

    return pd.DataFrame([s.__dict__ for s in scores])
