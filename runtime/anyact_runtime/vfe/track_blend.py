"""The blend of a joint's forward and backward tracks between keyframes (path A of the video
feature extractor; the rule is described in :mod:`anyact_runtime.vfe.tracking`'s docstring,
"Forward and backward"): the agreement switch, the drift-corrected blend of tracks that never
meet, the confident-track choice, the blended confidence, and the filling of short gaps between
two keyframes (:func:`fill_gaps`)."""
from __future__ import annotations

import numpy as np

from ..cue.keypoints import Keyframe
from ..motion.skeleton import CUE_JOINT_NAMES

__all__ = ["AGREEMENT_CONF", "combine_tracks", "fill_gaps"]

_NJ = len(CUE_JOINT_NAMES)
AGREEMENT_CONF = 0.6   # the confidence of a forward and a backward track that meet exactly (see combine_tracks)


def combine_tracks(frames: list[int], kfs: list[Keyframe], tracks: dict, disagreement: float,
             sx: float, sy: float, return_conf: bool = False, arrive: dict | None = None,
             min_conf: float | None = None, switch: bool = True, drift: bool = False,
             radius: np.ndarray | None = None):
    """Blend the forward and backward tracks (module docstring); returns original-pixel joints
    ``(M, 10, 2)`` and the mask ``(M, 10)`` over ``frames`` (and, with ``return_conf``, the
    blended confidence ``(M, 10)``: 1 on keyframes; tracks given as ``(xy, ok)`` count 1 where ok).

    ``arrive`` (``{"fwd": (xy, ok), "bwd": (xy, ok)}``, tracking px, filled on keyframes: where each
    pass got to before it was re-anchored there): where the two tracks disagree, the switch from
    the forward to the backward track is put where they agree best (:func:`_switch_points`) instead of
    halfway; None: halfway (the nearer keyframe's track). ``min_conf`` (the mask's confidence limit;
    None: neither of these): where they disagree and the chosen track is below it but the other is
    not, the other is used (a confident track rather than none); where they agree (within
    ``disagreement``), two tracks from two keyframes meeting is evidence of its own: the confidence
    is at least ``AGREEMENT_CONF * (1 - distance / disagreement)``. ``switch``: use ``arrive`` for the
    switch (``agreement_switch``); ``drift`` (``drift_correction``): where the two tracks agree once
    each one's drift is taken out (:func:`_drift_corrected`), their drift-corrected blend, with the
    same agreement confidence."""
    fwd, fwd_ok = tracks["fwd"][:2]
    bwd, bwd_ok = tracks["bwd"][:2]
    cf = tracks["fwd"][2] if len(tracks["fwd"]) > 2 else fwd_ok.astype(float)
    cb = tracks["bwd"][2] if len(tracks["bwd"]) > 2 else bwd_ok.astype(float)
    t = np.asarray(frames, dtype=np.float64)[:, None]
    m = len(frames)
    prev_a = np.full((m, _NJ), -np.inf)   # frame of the joint's keyframe at or before t
    next_b = np.full((m, _NJ), np.inf)    # ... at or after t
    exact = np.zeros((m, _NJ), bool)
    exact_xy = np.zeros((m, _NJ, 2))
    pos_of = {f: i for i, f in enumerate(frames)}
    for kf in kfs:
        for name, xy in kf.points.items():
            j = CUE_JOINT_NAMES.index(name)
            after, before = t[:, 0] >= kf.frame, t[:, 0] <= kf.frame
            prev_a[after, j] = np.maximum(prev_a[after, j], kf.frame)
            next_b[before, j] = np.minimum(next_b[before, j], kf.frame)
            exact[pos_of[kf.frame], j] = True
            exact_xy[pos_of[kf.frame], j] = xy
    f, b = np.nan_to_num(fwd), np.nan_to_num(bwd)
    both = fwd_ok & bwd_ok
    span = np.where(both, next_b - prev_a, 1.0)
    w_fwd = np.where(both, (next_b - t) / np.where(span > 0, span, 1.0), 1.0)[..., None]
    value = np.where(both[..., None], w_fwd * f + (1.0 - w_fwd) * b, np.where(fwd_ok[..., None], f, b))
    gap = np.linalg.norm(f - b, axis=-1)
    apart = both & (gap > disagreement)
    nearer_fwd = (t - prev_a) <= (next_b - t)
    if arrive is not None and switch:
        nearer_fwd = _switch_points(frames, kfs, f, b, fwd_ok, bwd_ok, arrive, nearer_fwd, disagreement)
    if min_conf is not None:  # the chosen one would be masked, the other not: the other
        nearer_fwd = np.where(apart & nearer_fwd & (cf < min_conf) & (cb >= min_conf), False, nearer_fwd)
        nearer_fwd = np.where(apart & ~nearer_fwd & (cb < min_conf) & (cf >= min_conf), True, nearer_fwd)
    value = np.where((apart & nearer_fwd)[..., None], f, value)
    value = np.where((apart & ~nearer_fwd)[..., None], b, value)
    corrected = np.zeros((m, _NJ), bool)
    if arrive is not None and drift:
        dvalue, dgap = _drift_corrected(frames, kfs, f, b, fwd_ok, bwd_ok, arrive, sx, sy, disagreement)
        # the corrected tracks agree: within the joint's feature patch (whose median motion both follow), at least
        # within ``disagreement``
        tol = np.maximum(disagreement, np.zeros(_NJ) if radius is None else np.asarray(radius, np.float64))
        corrected = both & (dgap <= tol)
        value = np.where(corrected[..., None], dvalue, value)
    out = np.stack([(value[..., 0] + 0.5) / sx, (value[..., 1] + 0.5) / sy], axis=-1)
    out = np.where(exact[..., None], exact_xy, out)
    if not return_conf:
        return out, fwd_ok | bwd_ok | exact
    wf = w_fwd[..., 0]
    conf = np.where(both, wf * cf + (1.0 - wf) * cb, np.where(fwd_ok, cf, np.where(bwd_ok, cb, 0.0)))
    conf = np.where(apart & nearer_fwd & ~corrected, cf, np.where(apart & ~nearer_fwd & ~corrected, cb, conf))
    if min_conf is not None:
        conf = np.where(both & ~apart, np.maximum(conf, AGREEMENT_CONF * (1.0 - gap / disagreement)), conf)
        if corrected.any():
            conf = np.where(corrected, np.maximum(conf, AGREEMENT_CONF * (1.0 - np.minimum(dgap / tol, 1.0))), conf)
    conf = np.where(exact, 1.0, conf)
    return out, fwd_ok | bwd_ok | exact, conf


def _switch_points(frames: list[int], kfs: list[Keyframe], f: np.ndarray, b: np.ndarray, fwd_ok: np.ndarray,
                   bwd_ok: np.ndarray, arrive: dict, nearer_fwd: np.ndarray, disagreement: float) -> np.ndarray:
    """Where the forward track (from keyframe ``a``) and the backward one (from ``b``) disagree, which
    one to use: the forward track before the frame ``s`` where the two agree best, the backward one
    after it (at ``s`` itself, the nearer keyframe's). A track that went wrong stays wrong, so the
    frame where both still agree is the last one the forward track is known good and the first one
    the backward track is. ``s`` can be a keyframe: how far the backward track arrived from the
    point clicked on ``a`` (then it is used over the whole stretch) or the forward one from ``b``.
    Only where the two meet (within ``disagreement``) somewhere: tracks that never meet say nothing of
    where either went wrong, and keep ``nearer_fwd`` (halfway), as do frames outside two keyframes of a joint.
    Returns ``use_fwd`` (M, 10)."""
    pos_of = {fr: i for i, fr in enumerate(frames)}
    use_fwd = nearer_fwd.copy()
    for j, name in enumerate(CUE_JOINT_NAMES):
        ks = sorted(pos_of[k.frame] for k in kfs if name in k.points)
        for ia, ib in zip(ks[:-1], ks[1:]):
            if ib - ia < 2:
                continue
            d = _meet_distances(j, ia, ib, f, b, fwd_ok, bwd_ok, arrive)
            if not (d <= disagreement).any():  # they never meet: no evidence where either went wrong
                continue
            mid = 0.5 * (len(d) - 1)
            s = int(np.lexsort((np.abs(np.arange(len(d)) - mid), d))[0])  # best agreement; ties: nearest the middle
            k = np.arange(1, len(d) - 1)
            use_fwd[ia + 1:ib, j] = np.where(k == s, nearer_fwd[ia + 1:ib, j], k < s)
    return use_fwd


def _meet_distances(j: int, ia: int, ib: int, f: np.ndarray, b: np.ndarray, fwd_ok: np.ndarray, bwd_ok: np.ndarray,
                    arrive: dict) -> np.ndarray:
    """How far apart joint ``j``'s forward and backward tracks are over the stretch between its
    keyframes at positions ``ia < ib`` (both ends included, ``ib - ia + 1`` values): between them
    where both are valid, on ``a`` where the backward pass arrived against the forward track there,
    on ``b`` the forward pass's arrival against the backward track; inf where not known. The
    tracks "meet" where this is within ``disagreement``."""
    (af, af_ok), (ab, ab_ok) = arrive["fwd"], arrive["bwd"]
    d = np.full(ib - ia + 1, np.inf)
    both = fwd_ok[ia + 1:ib, j] & bwd_ok[ia + 1:ib, j]
    d[1:-1] = np.where(both, np.linalg.norm(f[ia + 1:ib, j] - b[ia + 1:ib, j], axis=1), np.inf)
    if ab_ok[ia, j] and fwd_ok[ia, j]:
        d[0] = float(np.linalg.norm(ab[ia, j] - f[ia, j]))
    if af_ok[ib, j] and bwd_ok[ib, j]:
        d[-1] = float(np.linalg.norm(af[ib, j] - b[ib, j]))
    return d


def _drift_corrected(frames: list[int], kfs: list[Keyframe], f: np.ndarray, b: np.ndarray, fwd_ok: np.ndarray,
                     bwd_ok: np.ndarray, arrive: dict, sx: float, sy: float, disagreement: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Between two keyframes ``a < b`` of a joint, each track with its drift taken out: the forward
    track plus ``w * (click_b - where it arrived on b)``, the backward one plus ``(1 - w) * (click_a -
    where it arrived on a)``, ``w = (t - a) / (b - a)`` (a drift that grows linearly with the time since
    the keyframe, removed so that each track ends on both clicks). Two tracks that followed the same
    motion but drifted (a smooth surface sliding under the patch: both arrive off by about the same
    vector) then coincide, and their blend ``(1 - w) * fwd' + w * bwd'`` is continuous through both
    keyframes, where picking either raw track jumps by the whole gap. Only where the raw tracks never
    meet (within ``disagreement``, the arrivals included): where they do, :func:`_switch_points` has
    evidence of where each went wrong (a jump onto a distractor is not a drift). Returns that blend
    (tracking px; where not computed: 0) and the distance of the corrected tracks (inf where not
    computed: such a stretch, an end whose arrival is unknown, frames where not both tracks are valid)."""
    pos_of = {fr: i for i, fr in enumerate(frames)}
    value, gap = np.zeros_like(f), np.full(f.shape[:2], np.inf)
    both = fwd_ok & bwd_ok
    (af, af_ok), (ab, ab_ok) = arrive["fwd"], arrive["bwd"]
    for j, name in enumerate(CUE_JOINT_NAMES):
        ks = sorted((pos_of[k.frame], k.points[name]) for k in kfs if name in k.points)
        for (ia, (xa, ya)), (ib, (xb, yb)) in zip(ks[:-1], ks[1:]):
            if ib - ia < 2 or not (af_ok[ib, j] and ab_ok[ia, j]):
                continue
            if (_meet_distances(j, ia, ib, f, b, fwd_ok, bwd_ok, arrive) <= disagreement).any():
                continue  # they meet: the agreement switch's case
            w = ((np.asarray(frames[ia + 1:ib], np.float64) - frames[ia]) / (frames[ib] - frames[ia]))[:, None]
            fc = f[ia + 1:ib, j] + w * (np.array([xb * sx - 0.5, yb * sy - 0.5]) - af[ib, j])
            bc = b[ia + 1:ib, j] + (1.0 - w) * (np.array([xa * sx - 0.5, ya * sy - 0.5]) - ab[ia, j])
            value[ia + 1:ib, j] = (1.0 - w) * fc + w * bc
            gap[ia + 1:ib, j] = np.where(both[ia + 1:ib, j], np.linalg.norm(fc - bc, axis=1), np.inf)
    return value, gap


def fill_gaps(frames: list[int], kfs: list[Keyframe], joints: np.ndarray, mask: np.ndarray, conf: np.ndarray,
              max_span: float, fill_conf: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Between two keyframes of a joint at most ``max_span`` frames apart, each run of frames where
    it is masked is placed on the straight line, in time, between where it was seen last before the
    run and first after it (a tracked position or the click itself), with confidence ``fill_conf``.
    Both ends are known inside one keyframe stretch, so this interpolates and never extrapolates;
    runs outside two keyframes of the joint, or between keyframes farther apart, stay masked.
    ``joints`` (M, 10, 2), ``mask`` / ``conf`` (M, 10) over ``frames``; returns them filled and
    ``filled`` (M, 10), the entries that were."""
    joints, mask, conf = joints.copy(), mask.copy(), conf.copy()
    filled = np.zeros(mask.shape, bool)
    pos_of = {fr: i for i, fr in enumerate(frames)}
    t = np.asarray(frames, np.float64)
    for j, name in enumerate(CUE_JOINT_NAMES):
        ks = sorted(pos_of[k.frame] for k in kfs if name in k.points)
        for ia, ib in zip(ks[:-1], ks[1:]):
            seg = slice(ia, ib + 1)  # both ends are keyframes, so valid
            ok = mask[seg, j]
            if frames[ib] - frames[ia] > max_span or ok.all():
                continue
            gap = np.flatnonzero(~ok) + ia
            for c in (0, 1):  # each lost frame between its nearest valid neighbours, linearly in time
                joints[gap, j, c] = np.interp(t[gap], t[seg][ok], joints[seg, j, c][ok])
            mask[gap, j], conf[gap, j], filled[gap, j] = True, fill_conf, True
    return joints, mask, conf, filled
