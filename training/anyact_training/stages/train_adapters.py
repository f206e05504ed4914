"""Motion condition learning: train the adapters on the frozen base masked transformer.

    python -m anyact_training.stages.train_adapters --stage 1                 # 3D-LA + 3D-GA, CE + 0.01 L_O
    python -m anyact_training.stages.train_adapters --stage 2                 # 2D-LA + 3D-GA (3D-LA frozen),
                                                                       # CE + 0.01 L_O + 10 L_3D
    ... --ablation no_l3d | no_ga | no_lo | ga_frozen                   # the ablations of `make eval`

Needs data/adapter (`make adapter-data`: base tokens + conditions of every source, augmented
copies, the procedural families) and the frozen base: `--base models/base/mask_transformer.onnx`
(the default; recovered exactly from the shipped graph, `recover.py`) or a runs/mask/best.pt.
`--init-cue PATH` warm-starts from the shipped cue graph's 2D-LA: stage 2 copies it whole, stage 1
copies its blocks into the 3D-LA (its condition encoder starts fresh). Each run resumes from
<out>/last.pt. Condition dropout: the local cue is dropped with probability 0.1 (so guidance can
switch it off) and the global adapter's input with probability 0.3 (it is absent at inference).
Text dropout on the rows that keep their cue (`augment.text_for_cue_row`): the caption becomes the
neutral prompt with probability 0.3 and the empty prompt (the unconditional vector) with 0.2, so
the cue branch cannot lean on the caption to pick the motion.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from anyact_runtime.cue.layout import GLOBAL_DIM, LOCAL2D_DIM, LOCAL3D_DIM, TOKEN_STRIDE

from ..adapters.adapter import Adapter, adapted_logits, freeze
from ..common import train_loop
from ..data.augment import NEUTRAL_PROMPT, TEXT_EMPTY_PROB, TEXT_NEUTRAL_PROB
from ..errors import TrainingError, run_main
from ..losses.adapter_losses import alignment_loss, orthogonality_loss
from ..models.generator import MaskTransformer, load_transformer
from .train_generator import TokenSet, corrupt, masked_token_loss

CUE_DROP = 0.1
MIN_FAST_SHARE = 0.1  # keep_faithful judges only pairs with at least this share of fast motion
GA_DROP = 0.3
LAMBDA_O = 0.01
LAMBDA_3D = 10.0


class ConditionSet(TokenSet):
    """Tokens + frame-aligned conditions (token i covers frames 4i .. 4i + 3)."""

    def __init__(self, tokens: Path, condition: Path | None, split: str):
        super().__init__(tokens, split)
        if condition is None:  # one file holds both (`make adapter-data`)
            c = np.load(tokens / f"{split}.npz")
            self.fstarts = c["fstarts"]
            self.sources = list(c["sources"])
        else:
            c = np.load(condition / f"{split}.npz")
            if list(c["names"]) != self.names or not np.array_equal(c["lengths"] // TOKEN_STRIDE, self.lengths):
                raise TrainingError(f"{condition / (split + '.npz')} and {tokens / (split + '.npz')} come from different "
                                 f"`make data` builds: rebuild both (make tokens condition-data)")
            self.fstarts = c["starts"]
            self.sources = ["bandai"] * len(self.names)
        caps = list(np.load(tokens / "captions.npz")["captions"])
        self.neutral = self.text[caps.index(NEUTRAL_PROMPT)] if NEUTRAL_PROMPT in caps else None
        self.local3d, self.glob, self.local2d = c["local3d"], c["global_"], c["local2d"]
        self.pool = np.flatnonzero(self.lengths >= 2)  # the takes random batches draw from

    def exclude_content(self, content: str | None) -> int:
        """Leave-content-out: random batches never draw a take of this Bandai content group
        (``_<content>`` in the take name, e.g. ``wave`` for wave-both/left/right-hand), nor any
        augmented copy (``#aug``: a recombined copy may carry another take's upper body, and its
        partner is not recorded). ``content=None`` drops only the augmented copies (the matched
        control run). Returns the number of takes left."""
        originals = [i for i in self.pool if "#aug" not in self.names[i]]
        keep = [i for i in originals if content is None or f"_{content}" not in self.names[i]]
        if content is not None and len(keep) == len(originals):
            raise TrainingError(f"--exclude-content {content!r}: no take name contains '_{content}'")
        self.pool = np.asarray(keep, np.int64)
        return len(keep)

    def weight_source(self, source: str, share: float) -> int:
        """Draw ``share`` of every random batch from the original (not augmented) takes of
        ``source`` (e.g. ``bandai``: the motion `make eval` tests), the rest from the whole pool
        as before. Returns the number of such takes."""
        if not 0.0 <= share <= 1.0:
            raise TrainingError(f"--source-share {share}: must be within [0, 1]")
        self.weighted = np.asarray([i for i in self.pool if self.sources[i] == source and "#aug" not in self.names[i]],
                                   np.int64)
        if share > 0 and not len(self.weighted):
            raise TrainingError(f"--source-share: no original take of source {source!r} in the pool")
        self.weighted_share = share
        return len(self.weighted)

    def keep_faithful(self, fidelity: Path, min_keep: float | None, min_fast: float = MIN_FAST_SHARE,
                      max_keep: float | None = None) -> int:
        """Random batches draw only from pairs whose tokens keep the cue's fast motion: drop every
        take whose condition has at least ``min_fast`` of its power above 1 Hz and whose decoded
        tokens keep less than ``min_keep`` of that power (``data.pair_fidelity``'s ``keep``, e.g.
        a copy sped up beyond what the vocabulary can say) or, with ``max_keep``, more than
        ``max_keep`` of it (tokens that add fast motion, e.g. jitter, the cue does not show).
        Returns the number of takes dropped."""
        if min_keep is not None and not 0.0 < min_keep <= 1.0:
            raise TrainingError(f"--min-beat-keep {min_keep}: must be within (0, 1]")
        if max_keep is not None and not max_keep >= 1.0:
            raise TrainingError(f"--max-beat-keep {max_keep}: must be at least 1")
        if not fidelity.is_file():
            raise TrainingError(f"--min-beat-keep / --max-beat-keep need {fidelity}: run "
                                f"`python -m anyact_training.data.pair_fidelity --tokens {fidelity.parent}`")
        f = np.load(fidelity)
        if list(f["names"]) != self.names:
            raise TrainingError(f"{fidelity} was measured on another build than {fidelity.parent}/train.npz: rerun pair_fidelity")
        lo, hi = (0.0 if min_keep is None else min_keep), (np.inf if max_keep is None else max_keep)
        bad = (f["fast"] >= min_fast) & ((f["keep"] < lo) | (f["keep"] > hi))
        before = len(self.pool)
        self.pool = np.asarray([i for i in self.pool if not bad[i]], np.int64)
        if hasattr(self, "weighted"):
            self.weighted = np.asarray([i for i in self.weighted if not bad[i]], np.int64)
        return before - len(self.pool)

    def _draw(self, rng, size: int) -> np.ndarray:
        share = getattr(self, "weighted_share", 0.0)
        n = int(round(share * size))
        if n == 0:
            return rng.choice(self.pool, size=size)
        return np.concatenate([rng.choice(self.weighted, size=n), rng.choice(self.pool, size=size - n)])

    def cond_batch(self, rng, size: int, max_tokens: int, pad_id: int, takes=None):
        takes = self._draw(rng, size) if takes is None else np.asarray(takes)
        lens = np.minimum(self.lengths[takes], max_tokens)
        n = int(lens.max())
        tok = np.full((len(takes), n), pad_id, np.int64)
        s = TOKEN_STRIDE
        l3 = np.zeros((len(takes), s * n, LOCAL3D_DIM), np.float32)
        gl = np.zeros((len(takes), s * n, GLOBAL_DIM), np.float32)
        l2 = np.zeros((len(takes), s * n, LOCAL2D_DIM), np.float32)
        views = rng.integers(0, self.local2d.shape[0], size=len(takes))
        for b, (t, ln) in enumerate(zip(takes, lens)):
            off = int(rng.integers(0, self.lengths[t] - ln + 1))
            tok[b, :ln] = self.tokens[self.starts[t] + off:self.starts[t] + off + ln, 0]
            f0 = self.fstarts[t] + s * off
            l3[b, :s * ln] = self.local3d[f0:f0 + s * ln]
            g = self.glob[f0:f0 + s * ln].copy()
            g[:, :2] -= g[:1, :2]  # the window's own start
            gl[b, :s * ln] = g
            l2[b, :s * ln] = self.local2d[views[b], f0:f0 + s * ln]
        caps = self.caption_ids[takes, rng.integers(0, self.caption_ids.shape[1], size=len(takes))]
        text = torch.from_numpy(self.text[caps])
        drop = torch.from_numpy((rng.random(len(takes)) < 0.1).astype(np.float32))
        return (torch.from_numpy(tok), torch.from_numpy(lens.astype(np.int64)), text, drop,
                torch.from_numpy(l3), torch.from_numpy(gl), torch.from_numpy(l2))


def load_base(path: Path) -> MaskTransformer:
    """The frozen base masked transformer: a shipped graph (.onnx, recovered exactly) or a checkpoint."""
    if Path(path).suffix == ".onnx":
        from ..models.recover import mask_transformer_from_onnx
        return freeze(mask_transformer_from_onnx(Path(path)))
    return freeze(load_transformer(path, MaskTransformer))


def warm_start(bundle: AdapterBundle, base: MaskTransformer, cue_graph: Path, stage: int) -> None:
    """Initialise the local adapter from the shipped 2D-LA (see the module docstring)."""
    from ..models.recover import cue_adapter_from_onnx
    # the adapter alone: its weights do not depend on the base, so a 2D-LA trained on the shipped
    # base is a warm start on a fine-tuned one too (the graph is parity-checked with its own base)
    shipped = cue_adapter_from_onnx(cue_graph, base, same_base=False)
    if stage == 2:
        bundle.local.load_state_dict(shipped.state_dict())
        return
    own = bundle.local.state_dict()
    own.update({k: v for k, v in shipped.state_dict().items() if not k.startswith("encoder.")})
    bundle.local.load_state_dict(own)


class AdapterBundle(torch.nn.Module):
    """The trainable (and frozen) adapters of one stage, saved together."""

    def __init__(self, base: MaskTransformer, stage: int, ablation: str):
        super().__init__()
        self.local = Adapter(base, "local3d" if stage == 1 else "local2d")
        self.glob = Adapter(base, "global") if ablation != "no_ga" else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stage", type=int, choices=[1, 2], required=True)
    ap.add_argument("--ablation", default="none", choices=["none", "no_l3d", "no_ga", "no_lo", "ga_frozen"])
    ap.add_argument("--tokens", type=Path, default=Path("data/adapter"), help="make adapter-data's output")
    ap.add_argument("--condition", type=Path, default=None, help="separate condition caches (the session-2 layout)")
    ap.add_argument("--base", type=Path, default=Path("models/base/mask_transformer.onnx"))
    ap.add_argument("--init-cue", type=Path, default=None, help="warm start from this cue graph's 2D-LA")
    ap.add_argument("--text-dropout", type=int, choices=[0, 1], default=1, help="text dropout on the cue rows")
    ap.add_argument("--stage1", type=Path, default=None, help="stage-1 run folder (default runs/adapter1[_<ablation>])")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=2e-4)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--exclude-content", default=None,
                    help="leave-content-out (make eval-ood part ii): train on no take of this Bandai content "
                         "group (e.g. wave) and on no augmented copy; validation is unchanged; 'none': "
                         "drop only the augmented copies (the matched control)")
    ap.add_argument("--source-share", type=float, default=0.0,
                    help="share of every batch drawn from the original takes of --source (0: uniform over the pool)")
    ap.add_argument("--source", default="bandai", help="the source --source-share weights")
    ap.add_argument("--min-beat-keep", type=float, default=None,
                    help="train only on pairs whose tokens keep at least this share of the cue's fast motion "
                         "(<tokens>/fidelity.npz from anyact_training.data.pair_fidelity; default: all pairs)")
    ap.add_argument("--max-beat-keep", type=float, default=None,
                    help="also drop the pairs whose tokens have more than this multiple of the cue's fast motion "
                         "(tokens that add fast motion the cue does not show; default: no upper bound)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    suffix = "" if args.ablation == "none" else f"_{args.ablation}"
    s1_suffix = suffix if args.ablation in ("no_ga", "no_lo") else ""  # these change stage 1 too
    out = args.out or Path("runs") / f"adapter{args.stage}{suffix}"
    base = load_base(args.base)
    c = base.c
    train = ConditionSet(args.tokens, args.condition, "train")
    val = ConditionSet(args.tokens, args.condition, "val")
    if args.exclude_content:
        content = None if args.exclude_content == "none" else args.exclude_content
        print(f"leave-content-out {args.exclude_content!r}: {train.exclude_content(content)} train takes", flush=True)
    if args.source_share > 0:
        n = train.weight_source(args.source, args.source_share)
        print(f"{args.source_share:.0%} of every batch from the {n} original {args.source} takes", flush=True)
    if args.min_beat_keep is not None or args.max_beat_keep is not None:
        n = train.keep_faithful(args.tokens / "fidelity.npz", args.min_beat_keep, max_keep=args.max_beat_keep)
        print(f"--min-beat-keep {args.min_beat_keep} --max-beat-keep {args.max_beat_keep}: {n} train takes dropped, "
              f"{len(train.pool)} left", flush=True)
    bundle = AdapterBundle(base, args.stage, args.ablation)
    if args.init_cue and not (out / "last.pt").exists():
        warm_start(bundle, base, args.init_cue, args.stage)
    la3d = None
    if args.stage == 2:
        s1_dir = args.stage1 or Path("runs") / f"adapter1{s1_suffix}"
        s1 = torch.load(s1_dir / "best.pt", map_location="cpu", weights_only=False)
        prev = AdapterBundle(base, 1, s1["config"]["ablation"])  # the stage-1 run's own variant
        prev.load_state_dict(s1["model"])
        la3d = freeze(prev.local)
        if bundle.glob is not None and prev.glob is not None:
            bundle.glob.load_state_dict(prev.glob.state_dict())
            if args.ablation == "ga_frozen":
                freeze(bundle.glob)
    lam_o = 0.0 if args.ablation == "no_lo" else LAMBDA_O
    lam_3d = 0.0 if args.ablation == "no_l3d" else LAMBDA_3D
    params = [p for p in bundle.parameters() if p.requires_grad]
    print(f"adapter stage {args.stage} ({args.ablation}): {sum(p.numel() for p in params) / 1e6:.2f} M trainable", flush=True)
    opt = torch.optim.AdamW(params, lr=args.lr, betas=(0.9, 0.99), weight_decay=1e-5)

    def losses(batch, rng, train_mode: bool):
        tok, lens, text, drop, l3, gl, l2 = batch
        b = len(lens)
        x, target = corrupt(tok, lens, c, rng)
        cue_drop = torch.from_numpy((rng.random(b) < CUE_DROP).astype(np.float32)) if train_mode else torch.zeros(b)
        if train_mode and args.text_dropout and train.neutral is not None:
            u = torch.from_numpy(rng.random(b))
            keep_cue = cue_drop == 0
            neutral = keep_cue & (u < TEXT_NEUTRAL_PROB)
            empty = keep_cue & (u >= TEXT_NEUTRAL_PROB) & (u < TEXT_NEUTRAL_PROB + TEXT_EMPTY_PROB)
            text = torch.where(neutral[:, None], torch.from_numpy(train.neutral)[None].expand_as(text), text)
            drop = torch.where(empty, torch.ones_like(drop), drop)
        emb = base.embed(x, text, drop)
        local_in = l3 if args.stage == 1 else l2
        res_local = bundle.local(emb, local_in, lens, cue_drop)
        sets = [res_local]
        l_o = torch.zeros(())
        if bundle.glob is not None:
            ga_drop = torch.from_numpy((rng.random(b) < GA_DROP).astype(np.float32)) if train_mode else torch.ones(b)
            res_g = bundle.glob(emb, gl, lens, ga_drop)
            sets.append(res_g)
            if lam_o > 0:
                l_o = orthogonality_loss(res_g, res_local, lens)
        logits = adapted_logits(base, x, text, drop, lens, sets)
        ce, acc = masked_token_loss(logits, tok, target)
        l_3d = torch.zeros(())
        if la3d is not None and lam_3d > 0:
            with torch.no_grad():
                res_3d = la3d(emb, l3, lens, cue_drop)
            l_3d = alignment_loss(res_local, res_3d, lens)
        return ce + lam_o * l_o + lam_3d * l_3d, ce, l_o, l_3d, acc

    def step_fn(step):
        rng = np.random.default_rng(args.seed * 1_000_003 + step)
        loss, ce, l_o, l_3d, acc = losses(train.cond_batch(rng, args.batch, c.max_tokens, c.pad_id), rng, True)
        return {"loss": loss, "ce": ce.detach(), "l_o": l_o.detach(), "l_3d": l_3d.detach(), "acc": acc.detach()}

    def eval_fn():
        rng = np.random.default_rng(12345)
        ces, accs = [], []
        for s in range(0, len(val), 64):
            takes = np.arange(s, min(s + 64, len(val)))
            _, ce, _, _, acc = losses(val.cond_batch(rng, len(takes), c.max_tokens, c.pad_id, takes), rng, False)
            ces.append(float(ce)); accs.append(float(acc))
        return {"val_ce": float(np.mean(ces)), "val_acc": float(np.mean(accs)), "score": float(np.mean(ces))}

    config = {"stage": args.stage, "ablation": args.ablation, "transformer": c.to_dict(),
              "lambda_o": lam_o, "lambda_3d": lam_3d, "args": {k: str(v) for k, v in vars(args).items()}}
    final = train_loop(out=out, model=bundle, opt=opt, steps=args.steps, lr=args.lr, warmup=100,
                       step_fn=step_fn, eval_fn=eval_fn, config=config,
                       eval_every=250 if args.steps > 1000 else args.steps)  # short (ablation) runs: once, at the end
    print(json.dumps(final))
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))
