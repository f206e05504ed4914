"""What every training stage shares: data windows, checkpoints with resume, the step loop."""
from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch


class FeatureSet:
    """One split of `make data` output, normalised by the train statistics."""

    def __init__(self, processed: Path, split: str, mean: np.ndarray | None = None, std: np.ndarray | None = None):
        processed = Path(processed)
        d = np.load(processed / f"{split}.npz")
        st = np.load(processed / "stats.npz")
        self.mean = st["mean"] if mean is None else mean
        self.std = st["std"] if std is None else std
        self.features = ((d["features"] - self.mean) / self.std).astype(np.float32)
        self.starts, self.lengths, self.names = d["starts"], d["lengths"], list(d["names"])
        manifest = json.loads((processed / "manifest.json").read_text())
        self.info = {t["file"]: t for t in manifest["takes"] if t["split"] == split}

    def __len__(self) -> int:
        return len(self.names)

    def take(self, i: int) -> np.ndarray:
        return self.features[self.starts[i]:self.starts[i] + self.lengths[i]]

    def windows(self, rng: np.random.Generator, batch: int, length: int) -> np.ndarray:
        """Random windows (batch, length, D) from takes at least `length` long, length-weighted."""
        ok = np.flatnonzero(self.lengths >= length)
        w = (self.lengths[ok] - length + 1).astype(np.float64)
        takes = rng.choice(ok, size=batch, p=w / w.sum())
        offs = (rng.random(batch) * (self.lengths[takes] - length + 1)).astype(np.int64)
        idx = (self.starts[takes] + offs)[:, None] + np.arange(length)[None]
        return self.features[idx]


def lr_at(step: int, base: float, warmup: int, total: int) -> float:
    if step < warmup:
        return base * (step + 1) / warmup
    p = min(1.0, (step - warmup) / max(1, total - warmup))
    return base * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * p)))


def save_checkpoint(path: Path, **state) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)  # atomic: a kill mid-save never corrupts the last checkpoint


def train_loop(*, out: Path, model: torch.nn.Module, opt: torch.optim.Optimizer, steps: int, lr: float,
               warmup: int, step_fn: Callable[[int], dict], eval_fn: Callable[[], dict], config: dict,
               eval_every: int = 500, ckpt_every: int = 200, log_every: int = 50) -> dict:
    """Run `step_fn(step) -> {loss: tensor, ...}` for `steps` steps with resume from out/last.pt.

    Writes out/last.pt (every ckpt_every steps), out/best.pt (best eval 'score', lower is better),
    out/log.jsonl. Returns the final eval."""
    out.mkdir(parents=True, exist_ok=True)
    ckpt = out / "last.pt"
    step, best = 0, float("inf")
    if ckpt.exists():
        st = torch.load(ckpt, map_location="cpu", weights_only=False)
        model.load_state_dict(st["model"]); opt.load_state_dict(st["opt"])
        step, best = st["step"], st.get("best", best)
        torch.set_rng_state(st["torch_rng"])
        print(f"resumed from {ckpt} at step {step}", flush=True)
    log = open(out / "log.jsonl", "a")
    t0, last = time.time(), {}
    while step < steps:
        for g in opt.param_groups:
            g["lr"] = lr_at(step, lr, warmup, steps)
        model.train()
        res = step_fn(step)
        opt.zero_grad(set_to_none=True)
        res["loss"].backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        step += 1
        if step % log_every == 0:
            rec = {"step": step, "lr": opt.param_groups[0]["lr"], "s_per_step": (time.time() - t0) / log_every,
                   **{k: float(v.detach() if hasattr(v, "detach") else v) for k, v in res.items()}}
            print(json.dumps(rec), flush=True); log.write(json.dumps(rec) + "\n"); log.flush()
            t0 = time.time()
        if step % eval_every == 0 or step == steps:
            model.eval()
            with torch.no_grad():
                last = eval_fn()
            last["step"] = step
            print("eval", json.dumps(last), flush=True); log.write(json.dumps({"eval": last}) + "\n"); log.flush()
            if last["score"] < best:
                best = last["score"]
                save_checkpoint(out / "best.pt", model=model.state_dict(), step=step, eval=last, config=config)
        if step % ckpt_every == 0 or step == steps:
            save_checkpoint(ckpt, model=model.state_dict(), opt=opt.state_dict(), step=step, best=best,
                            torch_rng=torch.get_rng_state(), config=config)
    return last
