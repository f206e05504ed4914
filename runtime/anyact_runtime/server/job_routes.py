"""The job endpoints of ``anyact serve``: listing, status, cancel, delete, downloads, and the
submission (``POST /jobs``) and probing (``POST /probe``) of uploads (the routes table is
:mod:`.routes`).

Submitting a job (``POST /jobs``) streams the upload into ``<data>/tmp/<random>/`` (limits
enforced while reading, :mod:`.uploads`), validates everything (options, text, the video via
``probe``, a cue via ``Cue.load``, keypoints via ``load_keypoints``), moves the directory to
``<data>/jobs/<id>/input`` and inserts the queued row: a 202 means the job is on disk and in
the database. Blocking work (SQLite, validation, file moves) runs in Starlette's thread pool;
the jobs themselves run in the worker processes (:mod:`.worker`).
"""
from __future__ import annotations

import json
import os
import re
import shutil
import time
import uuid
from pathlib import Path

from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import FileResponse, Response

from . import validate as V
from .errors import HttpError
from .jobs import STATUSES, fsync_dir
from .responses import context_of, jresp, query_of, queue_full
from .settings import ServerContext, tmpdir, validation_slot
from .uploads import Body, FieldRule, boundary_of, content_type_of, parse_multipart

DOWNLOADS = {"result.bvh": "application/octet-stream", "preview.mp4": "video/mp4",
             "preview.avi": "video/x-msvideo", "preview.gif": "image/gif", "cue.npz": "application/octet-stream"}
JOB_ID = re.compile(r"^[0-9a-f]{32}$")


# ----------------------------------------------------------------------------------------------
# jobs: listing, status, cancel, delete, downloads
# ----------------------------------------------------------------------------------------------

async def jobs(request: Request) -> Response:
    if request.method == "POST":
        return await submit(request)
    return await run_in_threadpool(_list, context_of(request), query_of(request))


def _list(ctx: ServerContext, query: dict) -> Response:
    unknown = sorted(set(query) - {"limit", "offset", "status"})
    if unknown:
        raise HttpError(400, f"unknown query parameter(s) {', '.join(map(repr, unknown))}; use limit, offset, status")
    limit = _qint(query, "limit", 20, 1, 200)
    offset = _qint(query, "offset", 0, 0, 10**9)
    status = query.get("status")
    if status is not None and status not in STATUSES:
        raise HttpError(400, f"status must be one of {', '.join(STATUSES)}, got {status[:40]!r}", "status")
    rows, total = ctx.store.list(limit, offset, status)
    nxt = offset + len(rows) if offset + len(rows) < total else None
    return jresp(200, {"jobs": [job_view(r, brief=True) for r in rows], "total": total, "limit": limit,
                       "offset": offset, "next_offset": nxt})


def _job(ctx: ServerContext, job_id: str) -> dict:
    if not JOB_ID.match(job_id):
        raise HttpError(404, f"no job {job_id[:60]!r}: job ids are 32 lower-case hex characters")
    row = ctx.store.get(job_id)
    if row is None:
        raise HttpError(404, f"no job {job_id!r} on this server")
    return row


def job(request: Request) -> Response:
    ctx, job_id = context_of(request), request.path_params["job_id"]
    if request.method == "DELETE":
        return _delete(ctx, job_id)
    return jresp(200, job_view(_job(ctx, job_id)))


def _delete(ctx: ServerContext, job_id: str) -> Response:
    """DELETE /jobs/{id}: cancel a queued or running job; delete a finished one (its row and files)."""
    row = _job(ctx, job_id)
    if row["status"] not in ("queued", "running"):
        if not ctx.store.delete_finished(job_id):
            row = _job(ctx, job_id)  # it changed meanwhile
            raise HttpError(409, f"job {job_id} is {row['status']}: it cannot be deleted now")
        shutil.rmtree(ctx.data / "jobs" / job_id, ignore_errors=True)
        if ctx.janitor is not None:
            ctx.janitor.forget(job_id)
        return jresp(200, {"id": job_id, "status": "deleted", "was": row["status"]})
    return _cancel(ctx, job_id)


def cancel(request: Request) -> Response:
    return _cancel(context_of(request), request.path_params["job_id"])


def _cancel(ctx: ServerContext, job_id: str) -> Response:
    row = _job(ctx, job_id)
    out = ctx.store.cancel(job_id)
    if out is None:
        raise HttpError(404, f"no job {job_id!r} on this server")
    before, after = out
    if after != "cancelled" or before == "cancelled":
        raise HttpError(409, f"job {job_id} is already {before}: nothing to cancel (DELETE /jobs/{job_id} deletes it)")
    return jresp(200, job_view(ctx.store.get(job_id) or row))


def download(request: Request) -> Response:
    ctx, job_id, name = context_of(request), request.path_params["job_id"], request.path_params["name"]
    row = _job(ctx, job_id)
    job_dir = ctx.data / "jobs" / job_id
    path = job_dir / name
    if name == "cue.npz" and not path.is_file() and "cue" in row["spec"].get("inputs", {}):
        path = job_dir / "input" / "cue.npz"  # the uploaded cue
    elif row["status"] != "done":
        msg = f"job {job_id} is {row['status']}"
        if row["status"] in ("queued", "running"):
            raise HttpError(409, f"{msg}: {name} is not ready yet (poll GET /jobs/{job_id})")
        raise HttpError(409, f"{msg}: there is no {name}" + (f" ({row['message']})" if row.get("message") else ""))
    if not path.is_file():
        files = (row.get("result") or {}).get("files", [])
        hint = {"cue.npz": "only video and cue jobs have a cue",
                "result.bvh": "the result file is missing on disk"}.get(name, "a preview was not rendered "
                                                                              "(options.preview) or is unavailable")
        raise HttpError(404, f"job {job_id} has no {name}: {hint}; it has {', '.join(files) or 'no files'}")
    _check_range(request.headers.get("range"), path.stat().st_size)
    ctype = DOWNLOADS[name]
    inline = ctype.startswith(("video/", "image/"))
    # Starlette's FileResponse: Content-Length, HEAD and (single or multiple) Range requests
    return FileResponse(path, media_type=ctype, filename=f"anyact-{job_id[:8]}-{name}",
                        content_disposition_type="inline" if inline else "attachment",
                        headers={"X-Content-Type-Options": "nosniff"})


def _check_range(rng: str | None, size: int) -> None:
    """A ``Range`` that FileResponse would refuse in plain text: 416 in JSON instead."""
    if rng is None:
        return
    m = re.fullmatch(r"\s*bytes=((?:\d{0,18}-\d{0,18})(?:\s*,\s*\d{0,18}-\d{0,18})*)\s*", rng)
    specs = [r.strip().split("-") for r in m.group(1).split(",")] if m else []
    if not specs or any(not a and not b for a, b in specs) or any(a and b and int(a) > int(b) for a, b in specs):
        raise HttpError(416, f"unsupported Range {rng[:60]!r} (give 'bytes=a-b' ranges)",
                        headers={"Content-Range": f"bytes */{size}"})
    if all(a and int(a) >= size for a, _ in specs):
        raise HttpError(416, f"Range {rng[:60]!r} is outside the file ({size} bytes)",
                        headers={"Content-Range": f"bytes */{size}"})


def _qint(query: dict, name: str, default: int, lo: int, hi: int) -> int:
    if name not in query:
        return default
    v = query[name]
    if not re.fullmatch(r"\d{1,10}", v or ""):
        raise HttpError(400, f"{name} must be an integer in [{lo}, {hi}], got {v[:40]!r}", name)
    n = int(v)
    if not lo <= n <= hi:
        raise HttpError(400, f"{name} must be an integer in [{lo}, {hi}], got {n}", name)
    return n


def job_view(row: dict, brief: bool = False) -> dict:
    spec = row.get("spec") or {}
    jid = row["id"]
    files = {}
    result = row.get("result") or {}
    if row["status"] == "done":
        for name in result.get("files", []):
            files[name] = f"/jobs/{jid}/{name}"
    if "cue" in spec.get("inputs", {}):
        files.setdefault("cue.npz", f"/jobs/{jid}/cue.npz")
    text = spec.get("text")
    out = {"id": jid, "status": row["status"], "stage": row.get("stage"),
           "progress": round(float(row.get("progress") or 0), 3), "message": row.get("message"),
           "created": row.get("created"), "finished": row.get("finished"), "url": f"/jobs/{jid}"}
    if brief:
        out["text"] = text[:80] if text else None
        out["inputs"] = sorted(spec.get("inputs", {}))
        return out
    out.update({"started": row.get("started"), "attempts": row.get("attempts"),
                "warnings": row.get("warnings") or [], "timings": row.get("timings") or {},
                "text": text, "options": spec.get("options", {}), "inputs": spec.get("inputs", {}),
                "result": {k: v for k, v in result.items() if k != "files"} or None, "files": files})
    if row["status"] in ("queued", "running"):
        out["elapsed_s"] = round(time.time() - float(row.get("created") or time.time()), 3)
    return out


# ----------------------------------------------------------------------------------------------
# submission and probing
# ----------------------------------------------------------------------------------------------

async def probe(request: Request) -> Response:
    ctx = context_of(request)
    body = request.state.body = Body(request.scope, request.receive, ctx.settings)
    ctype, params = content_type_of(request.scope)
    if ctype != "multipart/form-data":
        raise HttpError(415, f"POST /probe takes multipart/form-data with a 'video' file, got {ctype!r}")
    tmp = await run_in_threadpool(tmpdir, ctx)
    try:
        parts = await parse_multipart(body, boundary_of(params), {"video": FieldRule(True, body.limit, "upload")},
                                      tmp, V.check_filename)
        part = parts.get("video")
        if part is None or part.size == 0:
            raise HttpError(400, "POST /probe needs a non-empty 'video' file", "video")
        return await run_in_threadpool(_probe, ctx, part, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _probe(ctx: ServerContext, part, tmp: Path) -> Response:
    target = tmp / V.video_file_name(part.filename)
    os.replace(part.path, target)
    label = f"video {part.filename!r}" if part.filename else "video"
    with validation_slot(ctx):
        info = V.check_video(target, label, ctx.settings.max_seconds, ctx.model_seconds)
    d = info.to_dict()
    d.pop("path", None)
    d["bytes"] = part.size
    return jresp(200, d)


async def submit(request: Request) -> Response:
    ctx = context_of(request)
    s = ctx.settings
    body = request.state.body = Body(request.scope, request.receive, s)
    ctype, params = content_type_of(request.scope)
    if ctype not in ("multipart/form-data", "application/json"):
        raise HttpError(415, f"POST /jobs takes multipart/form-data (fields video or cue, text, keypoints, options) "
                             f"or application/json ({{\"text\": ..., \"options\": {{...}}}}); got Content-Type "
                             f"{ctype[:60]!r}")
    if request.scope.get("query_string"):
        raise HttpError(400, "POST /jobs takes no query parameters: put them in the form's 'options' JSON")
    if await run_in_threadpool(ctx.store.count, "queued") >= s.queue:
        raise await run_in_threadpool(queue_full, ctx)
    tmp = await run_in_threadpool(tmpdir, ctx)
    try:
        if ctype == "application/json":
            raw_json = await body.read_all(V.MAX_OPTIONS_BYTES + V.MAX_TEXT_BYTES * 8, "the JSON body")
            obj = V.parse_json(raw_json, "the JSON body", field="")
            if not isinstance(obj, dict):
                raise HttpError(400, f"the JSON body must be an object {{\"text\": ..., \"options\": {{...}}}}, "
                                     f"got {type(obj).__name__}")
            extra = sorted(set(obj) - {"text", "options"})
            if extra:
                raise HttpError(400, f"unknown key(s) {', '.join(map(repr, extra))} in the JSON body; a JSON job has "
                                     f"'text' and 'options' (uploads need multipart/form-data)")
            text_raw, options_obj, parts = obj.get("text"), obj.get("options"), {}
            if text_raw is not None and not isinstance(text_raw, str):
                raise HttpError(400, f"text must be a string, got {type(text_raw).__name__}", "text")
        else:
            rules = {"video": FieldRule(True, body.limit, "video.upload"),
                     "cue": FieldRule(True, body.limit, "cue.npz"),
                     "keypoints": FieldRule(False, V.MAX_KEYPOINT_BYTES),
                     "text": FieldRule(False, V.MAX_TEXT_BYTES),
                     "options": FieldRule(False, V.MAX_OPTIONS_BYTES)}
            parts = await parse_multipart(body, boundary_of(params), rules, tmp, V.check_filename)
            # an empty file input (no file chosen) arrives as filename="" and no bytes
            for name in ("video", "cue"):
                p = parts.get(name)
                if p is not None and p.size == 0 and not p.filename:
                    os.unlink(p.path)
                    del parts[name]
            text_raw = bytes(parts["text"].data) if "text" in parts else None
            options_obj = None
            if "options" in parts and parts["options"].data.strip():
                options_obj = V.parse_json(bytes(parts["options"].data), "options")
        job_id = await run_in_threadpool(_accept, ctx, parts, text_raw, options_obj, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return jresp(202, {"id": job_id, "status": "queued", "url": f"/jobs/{job_id}"}, {"Location": f"/jobs/{job_id}"})


def _accept(ctx: ServerContext, parts: dict, text_raw, options_obj, tmp: Path) -> str:
    """Validate, make the upload durable, insert the queued row (the 202 follows this commit)."""
    spec = _validate(ctx, parts, text_raw, options_obj, tmp)
    job_id = uuid.uuid4().hex
    job_dir = ctx.data / "jobs" / job_id
    for p in tmp.iterdir():
        with open(p, "rb") as f:
            os.fsync(f.fileno())
    job_dir.mkdir(parents=True)
    os.replace(tmp, job_dir / "input")
    fsync_dir(job_dir)
    fsync_dir(job_dir.parent)
    if not ctx.store.submit(job_id, spec, ctx.settings.queue):
        shutil.rmtree(job_dir, ignore_errors=True)
        raise queue_full(ctx)
    return job_id


def _validate(ctx: ServerContext, parts: dict, text_raw, options_obj, tmp: Path) -> dict:
    text = V.check_text(text_raw)
    options = V.check_options(options_obj, ctx.model_seconds, ctx.model_min_seconds)
    inputs: dict = {}
    video, cue = parts.get("video"), parts.get("cue")
    if video is not None and cue is not None:
        raise HttpError(400, "give either a video or a cue, not both", "video")
    kp_part = parts.get("keypoints")
    if kp_part is not None and video is None:
        raise HttpError(400, "keypoints were given without a video: they are clicked on a video's frames",
                        "keypoints")
    if video is None and cue is None:
        if text is None:
            raise HttpError(400, "nothing to do: give a 'text' prompt, and/or a 'video' file or a 'cue' .npz",
                            "text")
        for k in ("stride", "allow_sparse", "reanchor"):
            if k in options:
                raise HttpError(400, f"options.{k} only applies to a video job", f"options.{k}")
        for k, off in (("refine", 0.0), ("candidates", 1)):
            if options.get(k, off) != off:
                raise HttpError(400, f"options.{k} needs a video or a cue: it fits the motion to the cue",
                                f"options.{k}")
    else:
        if "seconds" in options:
            raise HttpError(400, "options.seconds cannot be used with a video or a cue: its length sets the "
                                 "motion's", "options.seconds")
        for k in ("stride", "allow_sparse", "reanchor"):
            if cue is not None and k in options:
                raise HttpError(400, f"options.{k} only applies to a video job", f"options.{k}")
        if options.get("reanchor") and kp_part is None:
            raise HttpError(400, "options.reanchor re-anchors the tracks of clicked keypoints: give 'keypoints' "
                                 "with the video", "options.reanchor")
    with validation_slot(ctx):
        if video is not None:
            if video.size == 0:
                raise HttpError(400, f"video {video.filename or ''!r} is empty (0 bytes), not a video", "video")
            target = tmp / V.video_file_name(video.filename)
            os.replace(video.path, target)
            label = f"video {video.filename!r}" if video.filename else "video"
            info = V.check_video(target, label, ctx.settings.max_seconds, ctx.model_seconds)
            stride = options.get("stride", 1)
            if stride > info.frame_count:
                raise HttpError(400, f"options.stride {stride} is larger than the video's {info.frame_count} "
                                     f"frames", "options.stride")
            d = info.to_dict()
            d.pop("path", None)
            inputs["video"] = {"file": target.name, "name": _display_name(video.filename),
                               "bytes": video.size, "info": d}
            if kp_part is not None:
                kp = V.parse_json(bytes(kp_part.data), "keypoints")
                V.check_keypoints(kp, info)
                (tmp / "keypoints.json").write_text(json.dumps(kp))
                inputs["keypoints"] = {"keyframes": len(kp.get("keyframes", [kp]))
                                       if isinstance(kp.get("keyframes", None), list) else 1}
        if cue is not None:
            if cue.size == 0:
                raise HttpError(400, "cue file is empty (0 bytes), not a cue .npz", "cue")
            label = f"cue {cue.filename!r}" if cue.filename else "cue"
            c = V.check_cue(cue.path, label, ctx.model_seconds)
            inputs["cue"] = {"file": "cue.npz", "name": _display_name(cue.filename), "bytes": cue.size,
                             "frames": int(c.num_frames), "fps": float(c.fps), "size": [int(v) for v in c.size]}
    return {"text": text, "options": options, "inputs": inputs, "submitted": time.time()}



def _display_name(name: str | None) -> str | None:
    return name[:120] if name else None
