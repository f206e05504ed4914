"""``anyact batch MANIFEST``: many generations from a manifest, on a local process pool (default)
or a Ray cluster (``--ray [ADDRESS]``).

The manifest is JSON Lines (one object a line; blank lines and lines starting with ``#`` are
skipped) or CSV (a header row). Each row names:

    output     the .bvh to write (required; relative paths are relative to the manifest)
    text       the prompt ("prompt" is accepted too); optional with a video or a cue
    video      a clip of any character, or
    cue        a cue .npz (not both)
    keypoints  with a video: clicked keypoint JSON (docs/keypoints.md)
    options    a JSON object (in CSV a JSON string) of the server's job options: seed, seconds,
               cond_scale, cue_scale, jump_height, arm_spread, path, stride, steps, temperature;
               in CSV also as their own columns (empty cells are ignored)

Every row is checked before anything runs; a bad row (and a row whose run fails) goes to the
failures manifest (``<manifest>.failures.jsonl`` or ``--failures``): one JSON object per bad
row, ``{"row": n, "error": "...", "spec": {...the row as given...}}``. Rows whose output already
exists are skipped (resumable: run the same command again after an interruption); outputs are
written to a temporary name and renamed, so a half-written file never counts as done. Same row
-> byte-identical BVH, whichever backend ran it.

Backends: a pool of spawn processes, each warming its ONNX sessions once (``--workers``,
default cores // 2), or Ray: one actor per worker (``num_cpus=1`` each) holding the sessions,
results handled as they finish. ``--ray`` alone starts a local Ray; ``--ray ADDRESS`` (e.g.
``ray://head:10001`` or ``auto`` on a cluster node) joins a cluster: every node needs this
package installed (``pip install anyact[batch]``) and must see the manifest's input and output
paths (a shared file system).

Exit code: 0 when every row is done or skipped, 2 when some row failed (the failures manifest
says why), and the summary JSON on stdout with ``--json``.
"""
from __future__ import annotations

import csv
import json
import os
import sys
import time
import traceback
from pathlib import Path

__all__ = ["read_manifest", "check_row", "run_row", "run_batch", "add_cli"]

FIELDS = ("output", "text", "prompt", "video", "cue", "keypoints", "options")
GENERATE_OPTIONS = ("seconds", "jump_height", "arm_spread", "path", "cond_scale", "cue_scale", "steps", "temperature")


class RowError(ValueError):
    pass


# ----------------------------------------------------------------------------------------------
# the manifest
# ----------------------------------------------------------------------------------------------

def _cell(v: str):
    v = v.strip()
    if v == "":
        return None
    try:
        return json.loads(v) if v[0] in "[{" or v in ("true", "false") else (int(v) if v.lstrip("-").isdigit()
                                                                             else float(v))
    except ValueError:
        return v


def read_manifest(path: str | Path) -> list[tuple[int, dict | str]]:
    """(row number, the row as given) for every row; a row that is not an object is returned as
    its raw text (it fails the check). Rows are numbered from 1 in file order (CSV: after the
    header)."""
    from .server.validate import OPTION_DOC
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"manifest {path}: no such file")
    text = path.read_text(encoding="utf-8-sig")
    rows: list[tuple[int, dict | str]] = []
    if path.suffix.lower() == ".csv":
        reader = csv.DictReader(text.splitlines())
        if not reader.fieldnames:
            raise ValueError(f"manifest {path}: empty CSV (it needs a header row with at least 'output')")
        unknown = [f for f in reader.fieldnames if f and f.strip() not in FIELDS and f.strip() not in OPTION_DOC]
        if unknown:
            raise ValueError(f"manifest {path}: unknown CSV column(s) {', '.join(map(repr, unknown))}; the columns are "
                             f"{', '.join(FIELDS)} and the options {', '.join(OPTION_DOC)}")
        for n, rec in enumerate(reader, 1):
            row: dict = {}
            opts: dict = {}
            for k, v in rec.items():
                if k is None:
                    row["_extra"] = v  # more cells than columns
                    continue
                k = k.strip()
                if k in OPTION_DOC:
                    c = _cell(v or "")
                    if c is not None:
                        opts[k] = c
                elif k == "options":
                    if (v or "").strip():
                        try:
                            row["options"] = json.loads(v)
                        except ValueError as e:
                            row["options"] = f"<not JSON: {e}>"
                elif (v or "").strip():
                    row[k] = v.strip()
            if opts:
                if isinstance(row.get("options"), dict):
                    row["options"] = {**row["options"], **opts}
                elif "options" not in row:
                    row["options"] = opts
            rows.append((n, row))
        return rows
    n = 0
    for line in text.splitlines():
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        n += 1
        try:
            obj = json.loads(s)
        except ValueError as e:
            rows.append((n, f"<not JSON: {e}>: {s[:200]}"))
            continue
        rows.append((n, obj if isinstance(obj, dict) else s[:200]))
    return rows


def check_row(row, base: Path, max_seconds: float | None, min_seconds: float | None) -> dict:
    """The row -> a run spec (absolute paths, checked options); RowError names what is wrong."""
    from .server.errors import HttpError
    from .server.validate import check_options, check_text
    if not isinstance(row, dict):
        raise RowError(f"not a JSON object: {str(row)[:200]}")
    if "_extra" in row:
        raise RowError("the CSV row has more cells than the header has columns")
    unknown = sorted(set(row) - set(FIELDS))
    if unknown:
        raise RowError(f"unknown key(s) {', '.join(map(repr, unknown))}; a row has {', '.join(FIELDS)}")
    if "text" in row and "prompt" in row:
        raise RowError("give 'text' or 'prompt', not both")
    out = row.get("output")
    if not isinstance(out, str) or not out.strip():
        raise RowError("'output' (the .bvh to write) is required")
    spec: dict = {"output": str((base / out).resolve()) if not os.path.isabs(out) else out}
    if not spec["output"].lower().endswith(".bvh"):
        raise RowError(f"output {out!r} must end in .bvh")
    try:
        raw_text = row.get("text", row.get("prompt"))
        if raw_text is not None and not isinstance(raw_text, str):
            raise RowError(f"text must be a string, got {type(raw_text).__name__}")
        spec["text"] = check_text(raw_text)
        if isinstance(row.get("options"), str):
            raise RowError(f"options: {row['options']}")
        opts = check_options(row.get("options"), max_seconds, min_seconds)
    except HttpError as e:
        raise RowError(e.message) from None
    if "preview" in opts:
        raise RowError("options.preview is not supported by anyact batch (render with `anyact generate --preview`)")
    for k in ("video", "cue", "keypoints"):
        v = row.get(k)
        if v is None:
            continue
        if not isinstance(v, str) or not v.strip():
            raise RowError(f"{k} must be a file path, got {v!r}")
        p = Path(v) if os.path.isabs(v) else (base / v)
        if not p.is_file():
            raise RowError(f"{k} {v!r}: no such file")
        spec[k] = str(p.resolve())
    if "video" in spec and "cue" in spec:
        raise RowError("give either a video or a cue, not both")
    if "keypoints" in spec and "video" not in spec:
        raise RowError("keypoints were given without a video: they are clicked on a video's frames")
    if "video" not in spec and "cue" not in spec:
        if spec["text"] is None:
            raise RowError("nothing to do: give a 'text' prompt, and/or a 'video' or a 'cue'")
        if "stride" in opts:
            raise RowError("options.stride only applies to a video row")
    elif "seconds" in opts:
        raise RowError("options.seconds cannot be used with a video or a cue: its length sets the motion's")
    elif "cue" in spec and "stride" in opts:
        raise RowError("options.stride only applies to a video row")
    spec["options"] = opts
    return spec


# ----------------------------------------------------------------------------------------------
# running one row (in a pool process or a Ray actor)
# ----------------------------------------------------------------------------------------------

def warm() -> None:
    """Create the generator's ONNX sessions once per process (one short generation)."""
    from .generation.generator import generate
    generate(text="a person walks forward", seconds=0.8, seed=0)


def run_row(spec: dict) -> dict:
    """Generate one row and write its BVH (temporary name, then rename). Returns
    ``{"row", "output", "frames", "run_s"}`` or ``{"row", "error"}``; never raises."""
    from .errors import AnyActError
    from .generation.generator import generate
    t0 = time.perf_counter()
    out = Path(spec["output"])
    tmp = out.with_name(f".{out.name}.part-{os.getpid()}")
    try:
        opts = spec.get("options") or {}
        kwargs = {k: opts[k] for k in GENERATE_OPTIONS if opts.get(k) is not None}
        keypoints = None
        if spec.get("keypoints"):
            keypoints = json.loads(Path(spec["keypoints"]).read_text())
        if spec.get("video"):
            kwargs["stride"] = int(opts.get("stride", 1))
        motion = generate(text=spec.get("text"), seed=int(opts.get("seed", 0)), cue=spec.get("cue"),
                          video=spec.get("video"), keypoints=keypoints, **kwargs)
        out.parent.mkdir(parents=True, exist_ok=True)
        motion.save_bvh(tmp)
        os.replace(tmp, out)
        return {"row": spec.get("row"), "output": str(out), "frames": int(motion.num_frames),
                "run_s": round(time.perf_counter() - t0, 3), "pid": os.getpid(), "peak_rss_mb": _peak_rss_mb()}
    except (AnyActError, ValueError, OSError) as e:
        msg = str(e) or type(e).__name__
        if isinstance(e, OSError) and e.filename:
            msg = f"{e.filename}: {e.strerror or e}"
        return {"row": spec.get("row"), "error": msg}
    except Exception as e:  # a bug: reported for this row, the batch goes on
        return {"row": spec.get("row"), "error": f"internal error: {type(e).__name__}: {e}",
                "traceback": traceback.format_exc()[-2000:]}
    finally:
        try:
            tmp.unlink()
        except OSError:
            pass


def _peak_rss_mb() -> float:
    """This process's VmHWM (Linux), 0 where /proc is missing."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return round(int(line.split()[1]) / 1024.0, 1)
    except (OSError, ValueError):
        pass
    return 0.0


class RowActor:
    """The Ray actor: one per worker, holding the ONNX sessions (warmed at creation).

    Ray starts its workers at a lower priority (``worker_niceness``, +15 by default): on a busy
    machine an actor then gets a fraction of the CPU a pool process gets (measured 15-20x slower
    here under load). The actor takes back the driver's niceness ``nice`` where the OS allows it."""

    def __init__(self, nice: int | None = None):
        if nice is not None and os.nice(0) > nice:
            try:
                os.setpriority(os.PRIO_PROCESS, 0, int(nice))
            except OSError:
                pass
        warm()

    def niceness(self) -> int:
        return os.nice(0)

    def run(self, spec: dict) -> dict:
        return run_row(spec)


# ----------------------------------------------------------------------------------------------
# the batch
# ----------------------------------------------------------------------------------------------

def _default_workers() -> int:
    return max(1, (os.cpu_count() or 2) // 2)


def _run_pool(specs: list[dict], workers: int, on_result) -> None:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"), initializer=warm) as ex:
        futures = {ex.submit(run_row, s): s for s in specs}
        for f in as_completed(futures):
            try:
                on_result(f.result())
            except Exception as e:  # the process died (killed, out of memory)
                on_result({"row": futures[f]["row"], "error": f"the worker process failed: {type(e).__name__}: {e}"})


def _run_ray(specs: list[dict], workers: int | None, address: str | None, on_result) -> dict:
    try:
        import ray
        from ray.util import ActorPool
    except ImportError:
        raise ValueError("--ray needs the ray package: pip install 'anyact[batch]' (or ray)") from None
    started = False
    if not ray.is_initialized():
        kw = {"address": address} if address else {}
        if not address:  # a local Ray we start: its workers at our priority, not +15
            os.environ.setdefault("RAY_worker_niceness", "0")
        ray.init(include_dashboard=False, log_to_driver=False, logging_level="ERROR", **kw)
        started = True
    try:
        cpus = int(ray.cluster_resources().get("CPU", 1))
        n = max(1, min(workers or cpus, cpus, len(specs)))
        actor = ray.remote(num_cpus=1)(RowActor)
        actors = [actor.remote(os.nice(0)) for _ in range(n)]
        pool = ActorPool(actors)
        for res in pool.map_unordered(lambda a, s: a.run.remote(s), specs):
            on_result(res if isinstance(res, dict) else {"row": None, "error": repr(res)})
        nice = sorted(ray.get([a.niceness.remote() for a in actors]))
        for a in actors:
            ray.kill(a)
        return {"ray_workers": n, "ray_cpus": cpus, "ray_worker_niceness": nice}
    finally:
        if started:
            ray.shutdown()


def run_batch(manifest: str | Path, *, workers: int | None = None, ray_address: str | None = None,
              use_ray: bool = False, failures: str | Path | None = None, force: bool = False,
              log=None) -> dict:
    """Run a manifest; returns the summary (``done``, ``skipped``, ``failed``, ``failures``...)."""
    from .server.validate import model_max_seconds, model_min_seconds
    manifest = Path(manifest)
    base = manifest.resolve().parent
    t0 = time.perf_counter()
    rows = read_manifest(manifest)
    fail_path = Path(failures) if failures else manifest.with_name(manifest.stem + ".failures.jsonl")
    max_s, min_s = model_max_seconds(), model_min_seconds()
    failed: list[dict] = []
    specs: list[dict] = []
    skipped = 0
    outputs: dict[str, int] = {}
    for n, row in rows:
        try:
            spec = check_row(row, base, max_s, min_s)
            if spec["output"] in outputs:
                raise RowError(f"output {row.get('output')!r} is also row {outputs[spec['output']]}'s output")
            outputs[spec["output"]] = n
        except RowError as e:
            failed.append({"row": n, "error": str(e), "spec": row})
            continue
        spec["row"] = n
        out = Path(spec["output"])
        if not force and out.is_file() and out.stat().st_size > 0:
            skipped += 1
            continue
        specs.append(spec)
    done: list[dict] = []
    by_row = {n: row for n, row in rows}

    def on_result(res: dict) -> None:
        if "error" in res:
            failed.append({"row": res.get("row"), "error": res["error"], "spec": by_row.get(res.get("row"))})
            if log:
                log(f"row {res.get('row')}: failed: {res['error']}")
        else:
            done.append(res)
            if log:
                log(f"row {res['row']}: {res['output']} ({res['frames']} frames, {res['run_s']:.2f} s)")

    extra: dict = {}
    backend = "ray" if use_ray else "pool"
    if specs:
        if use_ray:
            extra = _run_ray(specs, workers, ray_address, on_result)
        else:
            _run_pool(specs, max(1, min(workers or _default_workers(), len(specs))), on_result)
    failed.sort(key=lambda f: (f["row"] is None, f["row"] or 0))
    if failed:
        with open(fail_path, "w", encoding="utf-8") as f:
            for rec in failed:
                f.write(json.dumps(rec) + "\n")
    elif fail_path.exists():
        fail_path.unlink()  # a resumed run that fixed every row: no stale failures
    peaks: dict = {}
    for d in done:
        peaks[d["pid"]] = max(peaks.get(d["pid"], 0.0), d.get("peak_rss_mb", 0.0))
    extra["peak_rss_mb_per_worker"] = sorted(peaks.values())
    return {"manifest": str(manifest), "backend": backend, "rows": len(rows), "done": len(done),
            "skipped": skipped, "failed": len(failed), "failures": str(fail_path) if failed else None,
            "wall_s": round(time.perf_counter() - t0, 3),
            "run_s_total": round(sum(d["run_s"] for d in done), 3), **extra}


def cmd_batch(args) -> dict:
    log = None if (args.json or args.quiet) else (lambda m: print(m, file=sys.stderr, flush=True))
    res = run_batch(args.manifest, workers=args.workers, use_ray=args.ray is not None,
                    ray_address=args.ray or None, failures=args.failures, force=args.force, log=log)
    if res["failed"]:
        args._exit_code = 2
    return res


def add_cli(subparsers, parents=()):
    p = subparsers.add_parser("batch", parents=list(parents),
                              help="run a manifest (JSONL or CSV) of generations on a process pool or Ray",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("manifest", help="JSONL or .csv: output, text, video | cue, keypoints, options per row")
    p.add_argument("--workers", type=int, default=None, help="processes (pool) or actors (Ray); default cores // 2 "
                                                              "(Ray: the cluster's CPUs)")
    p.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help="run on Ray: alone a local Ray, or ADDRESS of a cluster (ray://host:10001, auto)")
    p.add_argument("--failures", default=None, help="where to write the failed rows (default <manifest>.failures.jsonl)")
    p.add_argument("--force", action="store_true", help="re-run rows whose output exists")
    p.set_defaults(func=cmd_batch)
    return p


def main(argv=None) -> int:
    import argparse
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--json", action="store_true")
    common.add_argument("--quiet", action="store_true")
    ap = argparse.ArgumentParser(prog="python -m anyact_runtime.batch")
    sub = ap.add_subparsers(dest="command", required=True)
    add_cli(sub, parents=[common])
    args = ap.parse_args(["batch", *(argv if argv is not None else sys.argv[1:])])
    try:
        res = args.func(args)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(res, indent=1))
    return getattr(args, "_exit_code", 0)


if __name__ == "__main__":
    sys.exit(main())
