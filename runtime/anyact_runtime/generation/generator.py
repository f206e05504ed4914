"""The base text-to-motion generator at run time: ONNX graphs + the numpy sampling loop.

Graphs (``models/base/``, written by ``make export``):

* ``mask_transformer.onnx``: (tokens (B,N) int64, text (B,384), drop (B,), lengths (B,) int64)
  -> logits (B,N,C) of the base RVQ layer;
* ``residual_transformer.onnx``: (tokens (B,N,Q), q (B,), text, drop, lengths) -> logits of layer q;
* ``decoder.onnx``: tokens (B,N,Q) -> features (B,4N,257) (de-normalised);
* ``length_estimator.onnx``: text (B,384) -> logits over token lengths 0..max_tokens;
* ``base.json``: the model card and the configuration the sampler needs.

Guidance: the conditional and unconditional rows (drop flag 0 / 1) are batched in one
``session.run``; logits = u + scale (t - u), scale 4 by default.

With a cue (``models/condition/mask_transformer_cue.onnx``, the base + 2D-LA graph), three rows:
u (no text, no cue), t (text) and tc (text + cue), logits = u + cond_scale (t - u) + cue_scale
(tc - t). The cue graph's rows with ``cue_drop = 1`` still compute the adapter (its output is
multiplied by 0); ``BaseGenerator.split_cue_rows = True`` runs u and t on the plain base graph
and only tc on the cue graph instead: two runs per step, the same logits (checked once per
process by :meth:`BaseGenerator.split_rows_match`, which falls back to the one three-row run if
the two graphs disagree). ``make bench`` measures both: on an idle machine here the split was
slower (split / batched 1.41 at K = 1, 1.27 at K = 4), so the default is the one batched run.

Best-of-K (``SampleOptions.candidates``, cue only): K candidates are decoded side by side in
the same runs (3K cue rows per masked step, 2K residual rows per layer, K decoder rows), and the
one with the lowest JD-Min against the cue (:func:`~anyact_runtime.geometry.metrics.jd_min`, 100 views,
on the cue's valid joints) is returned. Candidate 0 draws from ``default_rng(seed)`` exactly
like K = 1 does (so K = 1 is the plain draw and every K >= 2 contains it), candidate k >= 1 from
``default_rng([seed, k])``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..cards import BaseCard
from ..errors import AnyActError
from ..motion.features import FPS, features_to_motion
from ..motion.motion import Motion
from ..resources import models_dir
from ..sessions import session
from .sampling import SampleOptions, guide, masked_decode, masked_decode_batch, residual_decode_batch, softmax
from .text import TextEncoder

MAX_SECONDS_DEFAULT = 10.0
SPLIT_CHECK_ATOL = 1e-4  # the base graph's u/t logits vs the cue graph's cue_drop = 1 rows


def candidate_rngs(seed: int, k: int) -> list[np.random.Generator]:
    """The K candidates' generators: candidate 0 is ``default_rng(seed)`` (the K = 1 draw),
    candidate i >= 1 ``default_rng([seed, i])``."""
    return [np.random.default_rng(int(seed) if i == 0 else [int(seed), i]) for i in range(k)]


class BaseGenerator:
    """Sessions are created once per process (see sessions.py); instances are cheap.

    ``split_cue_rows``: run the u and t guidance rows on the plain base graph and only tc on the
    cue graph (two runs per step) instead of all three on the cue graph (see the module
    docstring); the logits are the same either way."""

    split_cue_rows: bool = False  # measured slower on an idle machine (see the module docstring)

    def __init__(self, model_dir: str | Path | None = None, text_model_dir: str | Path | None = None,
                 cue_model_dir: str | Path | None = None):
        self.dir = Path(model_dir) if model_dir else models_dir() / "base"
        self.cue_dir = Path(cue_model_dir) if cue_model_dir else models_dir() / "condition"
        cue_graph = self.cue_dir / "mask_transformer_cue.onnx"
        self.cue = session(cue_graph) if cue_graph.is_file() else None
        card_path = self.dir / "base.json"
        if not card_path.is_file():
            raise AnyActError(f"base generator not found: {card_path} is missing (run `make export`)")
        self.card = BaseCard.load(card_path)
        self.num_codes = self.card.num_codes
        self.num_quantizers = self.card.num_quantizers
        self.max_tokens = self.card.max_tokens
        self.downsample = self.card.downsample
        self.mask_id = self.num_codes
        self.default_residual_layers = self.card.residual_layers
        self.mask = session(self.dir / "mask_transformer.onnx")
        self.residual = session(self.dir / "residual_transformer.onnx")
        self.decoder = session(self.dir / "decoder.onnx")
        self.length = session(self.dir / "length_estimator.onnx")
        self.text_dir = text_model_dir
        self._text: TextEncoder | None = None
        self._split_ok: bool | None = None

    @property
    def max_seconds(self) -> float:
        """One window of the transformers (10 s); longer motions are windowed (:mod:`.windows`)."""
        return self.max_tokens * self.downsample / FPS

    @property
    def max_total_seconds(self) -> float:
        """The longest cue generated (in windows); a model whose window is too short to stitch
        (at most twice the overlap, e.g. a tiny test model) generates one window only."""
        from .windows import MAX_TOTAL_SECONDS, OVERLAP_TOKENS
        if self.max_tokens <= 2 * OVERLAP_TOKENS:
            return self.max_seconds
        return MAX_TOTAL_SECONDS

    def text_vector(self, text: str | bytes | None) -> np.ndarray:
        """(384,) float32: the prompt's sentence vector; None = the explicit unconditional vector."""
        if self._text is None:
            self._text = TextEncoder(self.text_dir)
        if text is None:
            return self._text.unconditional(1)[0]
        return self._text.encode([text])[0]

    def tokens_for_seconds(self, seconds: float) -> int:
        if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not np.isfinite(seconds):
            raise AnyActError(f"seconds must be a number, got {seconds!r}")
        if not 0 < seconds <= self.max_seconds:
            raise AnyActError(f"seconds must be in (0, {self.max_seconds:g}], got {seconds:g} "
                              f"(the model generates at most {self.max_seconds:g} s; a longer motion follows a "
                              f"video or cue, generated in overlapping windows)")
        return int(max(1, round(seconds * FPS / self.downsample)))

    def estimate_tokens(self, text_vec: np.ndarray, rng: np.random.Generator) -> int:
        logits = self.length.run(None, {"text": text_vec[None].astype(np.float32)})[0][0]
        p = softmax(logits.astype(np.float64))
        p[:2] = 0.0  # at least 2 tokens (0.4 s)
        return int(rng.choice(len(p), p=p / p.sum()))

    # --- the three graph calls the loop needs ----------------------------------------------
    def mask_logits(self, ids: np.ndarray, text_vec: np.ndarray, drops: np.ndarray) -> np.ndarray:
        """Rows of one sequence under several drop flags: (R, N, C)."""
        r, n = len(drops), ids.shape[0]
        return self.mask.run(None, {
            "tokens": np.broadcast_to(ids, (r, n)).astype(np.int64),
            "text": np.broadcast_to(text_vec, (r, text_vec.shape[0])).astype(np.float32),
            "drop": np.asarray(drops, np.float32), "lengths": np.full(r, n, np.int64)})[0]

    def residual_logits(self, tokens: np.ndarray, q: int, text_vec: np.ndarray, drops: np.ndarray) -> np.ndarray:
        r, (n, nq) = len(drops), tokens.shape
        return self.residual.run(None, {
            "tokens": np.broadcast_to(tokens, (r, n, nq)).astype(np.int64), "q": np.full(r, q, np.int64),
            "text": np.broadcast_to(text_vec, (r, text_vec.shape[0])).astype(np.float32),
            "drop": np.asarray(drops, np.float32), "lengths": np.full(r, n, np.int64)})[0]

    def _need_cue(self) -> None:
        if self.cue is None:
            raise AnyActError(f"no cue adapter in {self.cue_dir}: generating from a cue needs "
                              f"mask_transformer_cue.onnx (run `make export-condition`)")

    def _cue_run(self, ids: np.ndarray, text_vec: np.ndarray, cue_feat: np.ndarray, drop, cue_drop) -> np.ndarray:
        """One cue-graph run over rows `ids` (R, N) with per-row drop / cue_drop flags."""
        r, n = ids.shape
        return self.cue.run(None, {
            "tokens": ids.astype(np.int64), "text": np.broadcast_to(text_vec, (r, text_vec.shape[0])).astype(np.float32),
            "drop": np.asarray(drop, np.float32), "lengths": np.full(r, n, np.int64),
            "cue": np.broadcast_to(cue_feat, (r,) + cue_feat.shape).astype(np.float32),
            "cue_drop": np.asarray(cue_drop, np.float32)})[0]

    def _base_run(self, ids: np.ndarray, text_vec: np.ndarray, drop) -> np.ndarray:
        r, n = ids.shape
        return self.mask.run(None, {
            "tokens": ids.astype(np.int64), "text": np.broadcast_to(text_vec, (r, text_vec.shape[0])).astype(np.float32),
            "drop": np.asarray(drop, np.float32), "lengths": np.full(r, n, np.int64)})[0]

    def split_rows_match(self) -> bool:
        """Whether the plain base graph gives the cue graph's u and t rows (cue_drop = 1) within
        SPLIT_CHECK_ATOL, on a fixed probe (checked once per generator): the u/t split is only
        used when it does (a cue graph exported on another base would not)."""
        if self._split_ok is None:
            self._need_cue()
            rng = np.random.default_rng(0)
            n = 4
            ids = rng.integers(0, self.num_codes, (2, n))
            ids[:, 1] = self.mask_id
            dims = {i.name: i.shape[-1] for i in self.cue.get_inputs()}
            text = rng.standard_normal(int(dims["text"])).astype(np.float32)
            cue_feat = rng.standard_normal((n * self.downsample, int(dims["cue"]))).astype(np.float32)
            drop = [1.0, 0.0]
            a = self._base_run(ids, text, drop)
            b = self._cue_run(ids, text, cue_feat, drop, [1.0, 1.0])
            self._split_ok = bool(np.abs(a - b).max() <= SPLIT_CHECK_ATOL)
        return self._split_ok

    def cue_rows(self, ids: np.ndarray, text_vec: np.ndarray, cue_feat: np.ndarray,
                 split: bool | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The guidance rows u (no text, no cue), t (text), tc (text + cue) of K sequences
        `ids` (K, N): three (K, N, C) arrays. `split` (default: ``split_cue_rows`` if the graphs
        agree, see :meth:`split_rows_match`): u and t on the base graph (2K rows, one run) and tc on
        the cue graph (K rows, one run); otherwise all 3K rows in one cue-graph run."""
        self._need_cue()
        ids = np.asarray(ids)
        kc, n = ids.shape
        if split is None:
            split = self.split_cue_rows and self.split_rows_match()
        if split:
            ut = self._base_run(np.repeat(ids, 2, axis=0), text_vec, np.tile(np.float32([1.0, 0.0]), kc))
            tc = self._cue_run(ids, text_vec, cue_feat, np.zeros(kc, np.float32), np.zeros(kc, np.float32))
            ut = ut.reshape(kc, 2, n, -1)
            return ut[:, 0], ut[:, 1], tc
        return self._three_rows(ids, text_vec, cue_feat, drop=(1.0, 0.0, 0.0), cue_drop=(1.0, 1.0, 0.0))

    def _three_rows(self, ids: np.ndarray, text_vec: np.ndarray, cue_feat: np.ndarray, drop, cue_drop):
        """Three rows per sequence of `ids` (K, N) in one cue-graph run, row r with flags drop[r] /
        cue_drop[r]: three (K, N, C) arrays."""
        kc, n = ids.shape
        rows = self._cue_run(np.repeat(ids, 3, axis=0), text_vec, cue_feat, np.tile(np.float32(drop), kc),
                             np.tile(np.float32(cue_drop), kc)).reshape(kc, 3, n, -1)
        return rows[:, 0], rows[:, 1], rows[:, 2]

    def guided_cue_logits(self, ids: np.ndarray, text_vec: np.ndarray, cue_feat: np.ndarray, opts: SampleOptions,
                          split: bool | None = None) -> np.ndarray:
        """The base layer's guided logits of K sequences `ids` (K, N) -> (K, N, C): u + cond_scale
        (t - u) + cue_scale (tc - t) (text first, the method's), or with ``opts.cue_first`` u +
        cue_scale (uc - u) + cond_scale (tc - uc), uc the cue without text (one three-row run)."""
        s1, s2 = np.float32(opts.cond_scale), np.float32(opts.cue_scale)
        if opts.cue_first:
            self._need_cue()
            u, uc, tc = self._three_rows(np.asarray(ids), text_vec, cue_feat, drop=(1.0, 1.0, 0.0), cue_drop=(1.0, 0.0, 0.0))
            return u + s2 * (uc - u) + s1 * (tc - uc)
        u, t, tc = self.cue_rows(ids, text_vec, cue_feat, split)
        return u + s1 * (t - u) + s2 * (tc - t)

    def cue_logits(self, ids: np.ndarray, text_vec: np.ndarray, cue_feat: np.ndarray) -> np.ndarray:
        """The three guidance rows u, t, tc of one sequence (N,): (3, N, C), all on the cue graph."""
        return np.stack([r[0] for r in self.cue_rows(np.asarray(ids)[None], text_vec, cue_feat, split=False)])

    def decode(self, tokens: np.ndarray) -> np.ndarray:
        return self.decoder.run(None, {"tokens": tokens[None].astype(np.int64)})[0][0]

    def decode_batch(self, tokens: np.ndarray) -> np.ndarray:
        """(K, N, Q) tokens -> (K, 4N, 257) features, one decoder run."""
        return self.decoder.run(None, {"tokens": np.asarray(tokens).astype(np.int64)})[0]

    def sample_tokens(self, text_vec: np.ndarray, n_tokens: int, uniform, opts: SampleOptions) -> np.ndarray:
        drops = np.array([0.0, 1.0], np.float32)  # [text, nothing]
        base = masked_decode(lambda ids: guide(self.mask_logits(ids, text_vec, drops), opts.cond_scale),
                             n_tokens, self.mask_id, self.num_codes, uniform, opts.steps, opts.keep_ratio, opts.temperature)
        return self._residual(base[None], text_vec, [uniform], opts)[0]

    def _residual(self, base: np.ndarray, text_vec: np.ndarray, uniforms, opts: SampleOptions,
                  fixed: np.ndarray | None = None) -> np.ndarray:
        """Residual layers of K candidates, base (K, N) -> (K, N, Q): 2K rows (t, u per candidate) a layer."""
        kc = base.shape[0]
        drops = np.tile(np.float32([0.0, 1.0]), kc)
        layers = self.default_residual_layers if opts.residual_layers is None else opts.residual_layers

        def logits(tokens, q):  # tokens (K, N, Q)
            r, (n, _) = 2 * kc, tokens.shape[1:]
            rows = self.residual.run(None, {
                "tokens": np.repeat(tokens, 2, axis=0).astype(np.int64), "q": np.full(r, q, np.int64),
                "text": np.broadcast_to(text_vec, (r, text_vec.shape[0])).astype(np.float32),
                "drop": drops, "lengths": np.full(r, n, np.int64)})[0]
            rows = rows.reshape(kc, 2, n, -1)
            return guide((rows[:, 0], rows[:, 1]), opts.cond_scale)

        return residual_decode_batch(logits, base, self.num_quantizers, self.num_codes, uniforms, opts.keep_ratio,
                                     opts.residual_temperature, min(layers, self.num_quantizers - 1), fixed=fixed)

    def sample_tokens_windowed(self, text_vec: np.ndarray, n_tokens: int, cue_feat: np.ndarray | None, uniform,
                               opts: SampleOptions, info: dict | None = None) -> np.ndarray:
        """Tokens (N, Q) of a motion longer than one window (:mod:`.windows`): windows of
        ``max_tokens`` overlapping by ``OVERLAP_TOKENS``, each window's overlap fixed to the previous
        window's tokens (masked-token inpainting), the cue (``(4N, 30)`` or None) sliced per window."""
        from .windows import OVERLAP_TOKENS, plan_windows, seams
        wins = plan_windows(n_tokens, self.max_tokens, OVERLAP_TOKENS)
        tokens = np.full((n_tokens, self.num_quantizers), -1, np.int64)
        drops = np.array([0.0, 1.0], np.float32)
        done = 0
        for a, b in wins:
            ov = max(0, done - a)
            fixed = np.full((b - a, self.num_quantizers), -1, np.int64)
            fixed[:ov] = tokens[a:a + ov]
            if cue_feat is not None:
                feat = cue_feat[a * self.downsample: b * self.downsample]

                def logits(ids, feat=feat):
                    return self.guided_cue_logits(ids, text_vec, feat, opts)
            else:
                def logits(ids):
                    return guide(self.mask_logits(ids[0], text_vec, drops), opts.cond_scale)[None]
            base = masked_decode_batch(logits, b - a, self.mask_id, self.num_codes, [uniform], opts.steps,
                                       opts.keep_ratio, opts.temperature, fixed=fixed[:, 0])
            tokens[a:b] = self._residual(base, text_vec, [uniform], opts, fixed=fixed)[0]
            done = b
        if info is not None:
            info["windows"] = {"tokens": [list(w) for w in wins], "seam_frames": seams(wins, self.downsample)}
        return tokens

    def sample_tokens_cue(self, text_vec: np.ndarray, cue_feat: np.ndarray, uniform, opts: SampleOptions,
                          split: bool | None = None) -> np.ndarray:
        """Two-scale guidance on the base layer: u + cond_scale (t - u) + cue_scale (tc - t);
        the residual layers are guided by the text only. cue_feat: (4N, 30) -> tokens (N, Q)."""
        return self.sample_tokens_cue_batch(text_vec, cue_feat, [uniform], opts, split)[0]

    def sample_tokens_cue_batch(self, text_vec: np.ndarray, cue_feat: np.ndarray, uniforms, opts: SampleOptions,
                                split: bool | None = None) -> np.ndarray:
        """:meth:`sample_tokens_cue` for K candidates side by side, candidate k drawing from
        `uniforms[k]`: tokens (K, N, Q), row k equal to the single run with stream k."""
        n = cue_feat.shape[0] // self.downsample

        def logits(ids):  # (K, N)
            return self.guided_cue_logits(ids, text_vec, cue_feat, opts, split)

        base = masked_decode_batch(logits, n, self.mask_id, self.num_codes, uniforms, opts.steps, opts.keep_ratio,
                                   opts.temperature)
        return self._residual(base, text_vec, uniforms, opts)

    def cue_features(self, cue) -> np.ndarray:
        """A Cue -> the model's (4N, 30) input: normalised at 20 fps, cropped to whole tokens."""
        from ..cue.cue import normalized
        from ..cue.layout import condition_rows
        joints, mask = normalized(cue)
        m = len(joints)
        if m / FPS > self.max_total_seconds + 1e-9:
            raise AnyActError(f"the cue lasts {m / FPS:.2f} s at {FPS:g} fps; at most {self.max_total_seconds:g} s "
                              f"are generated (in overlapping windows): pick a stretch with start/end "
                              f"(--start/--end seconds)")
        n = m // self.downsample
        if n < 1:
            raise AnyActError(f"the cue is too short: {m} frames at {FPS:g} fps, at least {self.downsample} needed")
        return condition_rows(joints, mask)[: n * self.downsample]

    def generate(self, text: str | bytes | None, seconds: float | None = None, seed: int = 0,
                 opts: SampleOptions | None = None, cue=None, info: dict | None = None) -> Motion:
        """Text (and optionally a Cue) -> Motion. With a cue, its length sets the motion's.
        With ``opts.candidates = K > 1`` (a cue is required) the K candidates' JD-Mins and the
        chosen one go to ``info["candidates"]`` (see :meth:`best_of`)."""
        opts = opts or SampleOptions()
        opts.validate()
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise AnyActError(f"seed must be a non-negative integer, got {seed!r}")
        if opts.candidates > 1 and cue is None:
            raise AnyActError(f"candidates={opts.candidates} needs a cue (a video or a cue file): the candidates "
                              f"are ranked by JD-Min against it; without one use candidates=1")
        text_vec = self.text_vector(text)
        if cue is not None:
            if seconds is not None:
                raise AnyActError("give either a cue or seconds: with a cue, the cue's length sets the motion's")
            feat = self.cue_features(cue)
            n = feat.shape[0] // self.downsample
            if n > self.max_tokens:
                if opts.candidates > 1:
                    raise AnyActError(f"candidates={opts.candidates} works on cues up to {self.max_seconds:g} s; this "
                                      f"one lasts {n * self.downsample / FPS:g} s (windowed): use candidates=1")
                rng = np.random.default_rng(int(seed))
                tokens = self.sample_tokens_windowed(text_vec, n, feat, lambda shape: rng.random(shape), opts, info)
                return features_to_motion(self.decode(tokens), FPS)
            if opts.candidates > 1:
                return self.best_of(text_vec, feat, cue, seed, opts, info)
            rng = np.random.default_rng(int(seed))
            tokens = self.sample_tokens_cue(text_vec, feat, lambda shape: rng.random(shape), opts)
        else:
            rng = np.random.default_rng(int(seed))
            n = self.tokens_for_seconds(seconds) if seconds is not None else self.estimate_tokens(text_vec, rng)
            if n > self.max_tokens:
                tokens = self.sample_tokens_windowed(text_vec, n, None, lambda shape: rng.random(shape), opts, info)
            else:
                tokens = self.sample_tokens(text_vec, n, lambda shape: rng.random(shape), opts)
        return features_to_motion(self.decode(tokens), FPS)

    def best_of(self, text_vec: np.ndarray, cue_feat: np.ndarray, cue, seed: int, opts: SampleOptions,
                info: dict | None = None) -> Motion:
        """Best-of-K: K = ``opts.candidates`` candidates (seeds from :func:`candidate_rngs`) decoded
        in the same runs, decoded to motions in one decoder run, ranked by JD-Min against the cue
        (cropped to the motion's frames, its valid joints); the lowest wins (ties: the lowest
        index). ``info["candidates"]`` (when `info` is a dict): ``count``, ``chosen`` (index),
        ``jd_min`` (each candidate's, in order) and ``seeds`` (what each candidate's
        ``default_rng`` was seeded with)."""
        from ..cue.cue import normalized
        from ..geometry.metrics import jd_min

        k = int(opts.candidates)
        rngs = candidate_rngs(seed, k)
        tokens = self.sample_tokens_cue_batch(text_vec, cue_feat, [g.random for g in rngs], opts)
        feats = self.decode_batch(tokens)
        motions = [features_to_motion(f, FPS) for f in feats]
        cj, cm = normalized(cue)
        f = motions[0].num_frames
        try:
            scores = [jd_min(m.joints(), cj[:f], cm[:f])[0] for m in motions]
        except ValueError as e:
            raise AnyActError(f"cannot rank the {k} candidates by JD-Min against the cue: {e}") from None
        best = int(np.argmin(scores))
        if info is not None:
            info["candidates"] = {"count": k, "chosen": best, "jd_min": [float(x) for x in scores],
                                  "seeds": [int(seed)] + [[int(seed), i] for i in range(1, k)]}
        return motions[best]


_default: BaseGenerator | None = None


def default_generator(reload: bool = False, cue_model_dir: str | Path | None = None) -> BaseGenerator:
    """The process-wide generator (created on first use); ``reload=True`` drops the cached one and
    builds it again, e.g. after the cue adapter's graph appeared in the models folder, or, with
    ``cue_model_dir``, on another cue graph's folder (an evaluation of a candidate graph)."""
    global _default
    if _default is None or reload:
        _default = BaseGenerator(cue_model_dir=cue_model_dir)
    return _default


DEFAULT_REFINE = 1.0  # cue-fit refinement strength when a cue is given and refine is not (see generate)


def generate(text: str | bytes | None = None, seconds: float | None = None, seed: int = 0, cue=None,
             jump_height: float | None = None, arm_spread: float | None = None, path=None,
             video=None, keypoints=None, stride: int = 1, extract: str = "auto", info: dict | None = None,
             progress=None, start: float | None = None, end: float | None = None, allow_sparse: bool = False,
             refine: float | None = None, reanchor: bool = False, cleanup: float | None = None,
             **sample_options) -> Motion:
    """Text (and a cue) -> Motion (20 fps, canonical skeleton). ``text=None`` generates without
    text (an empty string is an error, so "no text" is never an accident); ``seconds=None`` lets
    the length estimator choose; ``cue``: a :class:`~anyact_runtime.cue.cue.Cue` or a path to a cue
    ``.npz`` — its length sets the motion's. Same seed -> same motion (byte-identical BVH).

    ``candidates`` (an option, default 1; needs a cue when > 1): best-of-K — K candidates are
    drawn in the same model runs and the one closest to the cue (lowest JD-Min) is returned;
    ``info["candidates"]`` then holds each candidate's JD-Min and the chosen index (edits are
    applied after the choice). Candidate 0 is the K = 1 draw of the same seed.

    ``video`` (a clip path) runs the video feature extractor first (:func:`~anyact_runtime.vfe.router.
    extract_cue`: ``keypoints`` — a keypoint JSON path or dict — are tracked, otherwise the
    router picks a learned head; ``extract`` forces a path; ``stride`` skips frames), then
    generates from that cue. Pass a dict as ``info`` to receive what the extractor did (and the
    cue, under ``"cue"``); ``progress``: a :class:`~anyact_runtime.progress.Progress`.
    ``start`` / ``end`` (seconds, with ``video``) pick a stretch of the clip. If less than 60 % of
    the extracted cue is valid, :class:`~anyact_runtime.vfe.router.SparseCueError` names the frames where
    a keyframe would help; ``allow_sparse=True`` goes on anyway. ``reanchor=True`` (with keypoints):
    BlazePose re-anchors the tracks where it agrees with the clicks, else the animal head fills in
    their weak parts where it does (:mod:`~anyact_runtime.vfe.anchor`; ``info["reanchor"]``); off by
    default (it costs a detector pass over the clip). A cue (or video stretch) longer
    than 10 s, up to 60 s, is generated in overlapping windows (:mod:`.windows`;
    ``info["windows"]`` holds them and the seam frames); text-only ``seconds`` stay <= 10.

    Post-processes (geometric, never part of the learned result; README "Cue-fit refinement",
    "Clean-up filter"): ``refine`` (0..1; default ``None`` = :data:`DEFAULT_REFINE` with a cue,
    nothing without one) bends the head and limbs towards the cue in its best view
    (:func:`~anyact_runtime.generation.refine.refine_to_cue`; ``info["refine"]``: JD-Min before and
    after; ``refine=0``: the learned result alone). ``cleanup`` (a sigma in frames, 0..5; default
    ``None`` = :data:`~anyact_runtime.generation.cleanup.DEFAULT_CLEANUP`; 0: off) then low-passes
    rotations and root, feet on the floor kept (:func:`~anyact_runtime.generation.cleanup.clean_motion`;
    ``info["cleanup"]``: jitter before and after).

    Edits (see :mod:`anyact_runtime.motion.edits`), applied to the generated motion in this order:
    ``path`` (planar waypoints in metres, a post-hoc root override), ``jump_height`` (factor),
    ``arm_spread`` (degrees)."""
    from ..motion import edits

    if video is not None:
        if cue is not None:
            raise AnyActError("give either a video or a cue, not both")
        from ..vfe.router import extract_cue
        cue, extracted = extract_cue(video, keypoints, path=extract, stride=stride, progress=progress,
                                     start=start, end=end, allow_sparse=allow_sparse, reanchor=reanchor)
        if info is not None:
            info.update(extracted, cue=cue)
    elif keypoints is not None:
        raise AnyActError("keypoints were given without a video: they are clicked on a video's frames")
    elif start is not None or end is not None:
        raise AnyActError("start/end pick a stretch of a video: give video=... (a cue file is used whole)")
    if cue is not None and not hasattr(cue, "joints"):
        from ..cue.cue import Cue
        cue = Cue.load(cue)
    try:
        opts = SampleOptions(**sample_options)
    except TypeError as e:
        raise AnyActError(f"unknown generate() option: {e}") from None
    if refine is None:
        refine = DEFAULT_REFINE if cue is not None else 0.0
    elif refine:
        from .refine import check_strength
        refine = check_strength(refine, "refine")
        if cue is None:
            raise AnyActError(f"refine={refine:g} bends the motion towards a cue: give a video or a cue file")
    from .cleanup import DEFAULT_CLEANUP, check_sigma, clean_motion
    cleanup = DEFAULT_CLEANUP if cleanup is None else check_sigma(cleanup)
    motion = default_generator().generate(text, seconds, seed, opts, cue=cue, info=info)
    if refine:
        from ..cue.cue import normalized
        from .refine import refine_to_cue
        cj, cm = normalized(cue)
        motion, report = refine_to_cue(motion, cj[:motion.num_frames], cm[:motion.num_frames], refine)
        if info is not None:
            info["refine"] = report
    if cleanup:
        motion, report = clean_motion(motion, cleanup)
        if info is not None:
            info["cleanup"] = report
    if path is not None:
        motion = edits.follow_path(motion, path)
    if jump_height is not None:
        motion = edits.scale_jump(motion, jump_height)
    if arm_spread is not None:
        motion = edits.spread_arms(motion, arm_spread)
    return motion
