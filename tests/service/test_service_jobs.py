"""Jobs against a real server: upload → stream → download, concurrency, reconnects, watchers, cancel."""

from __future__ import annotations

import asyncio
import time

import httpx
import msgpack
import numpy as np
import pytest
from service_helpers import collect_stream, frames_of, upload, wait_job, wait_until

from pipeline import skeleton
from pipeline.mocap.bvh import WRITTEN_SCALE, load_bvh

pytestmark = pytest.mark.slow


def _stream_url(server, job: dict, start: int | None = None) -> str:
    return server.ws + job["stream_url"] + ("" if start is None else f"?from={start}")


def test_upload_stream_download(server, client, media, tmp_path):
    created = upload(client, media.clip)
    assert created.status_code == 201, created.text
    job = created.json()
    assert set(job) == {"id", "status_url", "stream_url", "video_url"}
    assert job["status_url"] == f"/v1/jobs/{job['id']}"

    messages = asyncio.run(collect_stream(_stream_url(server, job)))
    assert frames_of(messages) == list(range(media.clip_frames)), "one message per frame, in order"
    summary = messages[-1]
    assert summary["type"] == "summary" and summary["state"] == "done" and summary["frames"] == media.clip_frames
    records = messages[:-1]
    assert all(r["type"] == "frame" and isinstance(r["sent_at"], float) for r in records)
    friends = [r for r in records if r["b_pose"] is not None]
    assert friends, "the friend appears once the person is tracked"
    assert all(len(r["b_pose"]) == 14 and len(r["b_pose"][0]) == 3 for r in friends)
    assert all(r["a_pose"] is not None for r in friends)

    info = client.get(job["status_url"]).json()
    assert info["state"] == "done" and info["progress"] == 1.0
    assert info["frames_done"] == info["frames_total"] == media.clip_frames
    assert {"ingest", "background", "tracker", "trellis", "render", "encode"} <= set(info["stages"])
    assert all(stage["frames"] == media.clip_frames and stage["fps"] > 0 for stage in info["stages"].values())
    assert info["options"] == {"lag": 5, "layers": 2, "particles": 32, "estimate_size": False}
    assert info["summary"]["frames"] == media.clip_frames

    webm = client.get(job["video_url"], params={"format": "webm"})
    assert webm.status_code == 200 and webm.headers["content-type"] == "video/webm"
    assert webm.content[:4] == b"\x1a\x45\xdf\xa3"
    mp4 = client.get(job["video_url"], params={"format": "mp4"})
    assert mp4.status_code == 200 and mp4.headers["content-type"] == "video/mp4" and mp4.content[4:8] == b"ftyp"
    part = client.get(job["video_url"], params={"format": "mp4"}, headers={"Range": "bytes=100-299"})
    assert part.status_code == 206
    assert part.headers["content-range"] == f"bytes 100-299/{len(mp4.content)}"
    assert part.content == mp4.content[100:300]

    packed = client.get(f"/v1/jobs/{job['id']}/poses")
    assert packed.status_code == 200 and packed.headers["content-type"] == "application/x-msgpack"
    unpacker = msgpack.Unpacker(raw=False, strict_map_key=False)
    unpacker.feed(packed.content)
    stored = list(unpacker)
    assert [r["frame"] for r in stored[:-1]] == list(range(media.clip_frames)) and stored[-1]["type"] == "summary"
    as_json = client.get(f"/v1/jobs/{job['id']}/poses", headers={"Accept": "application/json"})
    assert as_json.headers["content-type"] == "application/json"
    body = as_json.json()
    assert body["frames"] == stored[:-1] and body["summary"]["frames"] == media.clip_frames
    # one person as BVH: the project's reader gives back the streamed poses' root and every bone's
    # direction (their lengths fixed at the means: a streamed friend stitched from partners of
    # several statures changes bone lengths at its seams, which fixed BVH offsets cannot)
    for person, key in (("friend", "b_pose"), ("tracked", "a_pose")):
        bvh = client.get(f"/v1/jobs/{job['id']}/poses", params={"format": "bvh", "person": person})
        assert bvh.status_code == 200 and bvh.text.startswith("HIERARCHY")
        path = tmp_path / f"{person}.bvh"
        path.write_text(bvh.text)
        poses = np.array([r[key] for r in stored[:-1] if r[key] is not None])
        read = load_bvh(path, fps=None, drop_reference=False, scale=WRITTEN_SCALE).positions
        assert read.shape == poses.shape and np.abs(read[:, 1] - poses[:, 1]).max() < 0.001  # the neck, the root
        for parent, child in skeleton.edges_for(skeleton.JOINTS):
            bone, bone_read = poses[:, child] - poses[:, parent], read[:, child] - read[:, parent]
            cos = np.sum(bone * bone_read, -1) / (np.linalg.norm(bone, axis=-1) * np.linalg.norm(bone_read, axis=-1))
            assert cos.min() > np.cos(0.01)
    # the stream carried exactly the pipeline's records (plus the times each was produced and sent)
    assert [{k: v for k, v in r.items() if k not in ("sent_at", "published_at")} for r in records] == stored[:-1]
    assert all(r.get("published_at", r["sent_at"]) <= r["sent_at"] for r in records)

    listed = client.get("/v1/jobs", params={"limit": 200}).json()
    assert job["id"] in [j["id"] for j in listed["jobs"]]


def test_client_file_name_is_never_a_path(server, client, media):
    created = upload(client, media.clip, filename="../../evil.mp4")
    assert created.status_code == 201, created.text
    job = wait_job(client, created.json()["id"])
    assert job["input_name"] == "../../evil.mp4"
    folder = server.data_dir / "jobs" / job["id"]
    assert (folder / "input.mp4").is_file()
    assert not list(server.data_dir.parent.rglob("evil*")), "nothing is written under the client's name"


def test_a_job_can_estimate_the_persons_size(client, media):
    created = upload(client, media.clip, estimate_size="true")
    assert created.status_code == 201, created.text
    job = wait_job(client, created.json()["id"])
    assert job["state"] == "done", job["error"]
    assert job["options"] == {"lag": 5, "layers": 2, "particles": 32, "estimate_size": True}


def test_four_jobs_at_once_stream_complete_and_in_order(server, client, media):
    """Four uploads back to back: two run (concurrency 2), two queue; every stream is complete and in order."""

    async def run() -> tuple[list, list[list[dict]], set]:
        seen_states: set[tuple[str, str]] = set()
        max_running = 0
        async with httpx.AsyncClient(base_url=server.url, timeout=30) as http:
            jobs = []
            for _ in range(4):
                with open(media.clip, "rb") as f:
                    r = await http.post("/v1/jobs", data={"model": "synth-handshake", "layers": "4", "particles": "64", "lag": "5"},
                                        files={"video": ("clip.mp4", f.read(), "video/mp4")})
                assert r.status_code == 201, r.text
                jobs.append(r.json())
            readers = [asyncio.create_task(collect_stream(_stream_url(server, job))) for job in jobs]
            deadline = time.monotonic() + 120
            while not all(t.done() for t in readers) and time.monotonic() < deadline:
                listed = (await http.get("/v1/jobs", params={"limit": 200})).json()["jobs"]
                ours = [j for j in listed if j["id"] in {job["id"] for job in jobs}]
                seen_states |= {(j["id"], j["state"]) for j in ours}
                max_running = max(max_running, sum(j["state"] == "running" for j in ours))
                await asyncio.sleep(0.05)
            streams = await asyncio.gather(*readers)
        return jobs, streams, seen_states, max_running

    jobs, streams, seen_states, max_running = asyncio.run(run())
    for stream in streams:
        assert frames_of(stream) == list(range(media.clip_frames))
        assert stream[-1]["type"] == "summary" and stream[-1]["state"] == "done"
    assert max_running <= 2, "never more jobs running than the configured concurrency"
    assert any(state == "queued" for _, state in seen_states), "uploads beyond the workers queue"
    for job in jobs:
        assert client.get(job["status_url"]).json()["state"] == "done"


def test_reconnect_from_n_gets_exactly_the_rest(server, client, media):
    """Disconnect after 10 frames, reconnect with ?from=10 (while the job runs, then again once done)."""
    job = upload(client, media.clip, layers=10, particles=256).json()
    first = asyncio.run(collect_stream(_stream_url(server, job), stop_after=10))
    rest = asyncio.run(collect_stream(_stream_url(server, job, 10)))
    assert frames_of(first) == list(range(10))
    assert frames_of(rest) == list(range(10, media.clip_frames)), "none lost, none repeated"
    assert rest[-1]["type"] == "summary"
    wait_job(client, job["id"])
    late = asyncio.run(collect_stream(_stream_url(server, job, 30)))
    assert frames_of(late) == list(range(30, media.clip_frames))
    assert late[-1]["state"] == "done"
    beyond = asyncio.run(collect_stream(_stream_url(server, job, 1000)))
    assert frames_of(beyond) == [] and beyond[-1]["type"] == "summary"


def test_many_watchers_and_a_slow_reader(server, client, media):
    """Five clients watch one job, two of them joining late; one reads nothing until the job is done."""
    job = upload(client, media.clip, layers=4, particles=64).json()

    async def watch():
        async def late(delay: float):
            await asyncio.sleep(delay)
            return await collect_stream(_stream_url(server, job))

        async def stalled():
            import websockets

            async with websockets.connect(_stream_url(server, job), max_queue=1) as ws:
                first = msgpack.unpackb(await ws.recv(), raw=False)
                # hold the connection without reading while the job finishes
                async with httpx.AsyncClient(base_url=server.url, timeout=10) as http:
                    deadline = time.monotonic() + 120
                    while (await http.get(job["status_url"])).json()["state"] != "done":
                        assert time.monotonic() < deadline, "the job stalled behind a reader that does not read"
                        await asyncio.sleep(0.1)
                rest = []
                while True:
                    rest.append(msgpack.unpackb(await asyncio.wait_for(ws.recv(), 30), raw=False))
                    if rest[-1]["type"] == "summary":
                        return [first] + rest

        return await asyncio.gather(*(collect_stream(_stream_url(server, job)) for _ in range(2)),
                                    late(0.5), late(1.0), stalled())

    for stream in asyncio.run(watch()):
        assert frames_of(stream) == list(range(media.clip_frames))
        assert stream[-1]["type"] == "summary" and stream[-1]["state"] == "done"


def test_cancel_while_running_and_health_stays_responsive(server, client, media):
    job = upload(client, media.long_clip, layers=10, particles=256).json()
    wait_until(lambda: client.get(job["status_url"]).json()["frames_done"] > 0, 60, what="the job to make progress")

    # the event loop is free while a job runs: health checks, status and metrics answer at once
    with httpx.Client(base_url=server.url, timeout=2.0) as quick:
        for _ in range(5):
            assert quick.get("/healthz").status_code == 200
        metrics = quick.get("/metrics").text
    assert 'vfriend_jobs{state="running"}' in metrics and "vfriend_stage_fps{stage=\"tracker\"}" in metrics
    assert client.get(job["status_url"]).json()["state"] == "running"

    folder = server.data_dir / "jobs" / job["id"]
    assert folder.is_dir()
    assert client.delete(f"/v1/jobs/{job['id']}").status_code == 204
    info = client.get(job["status_url"]).json()
    assert info["state"] == "cancelled" and info["frames_done"] < info["frames_total"]
    assert not folder.exists(), "a cancelled job's files are removed"
    stream = asyncio.run(collect_stream(_stream_url(server, job)))
    assert stream[-1] == {**stream[-1], "type": "summary", "state": "cancelled"}
    assert client.get(job["video_url"]).status_code == 409
    # deleting it again removes it for good
    assert client.delete(f"/v1/jobs/{job['id']}").status_code == 204
    assert client.get(job["status_url"]).status_code == 404
    assert client.delete(f"/v1/jobs/{job['id']}").status_code == 404


def test_a_failing_job_does_not_affect_another(server, client, media):
    """A model whose file went bad on disk fails its job; a job beside it finishes; the server stays up."""
    trained = client.post("/v1/models", json={"synth": "handshake", "takes": 1, "seed": 11, "n_states": 8}).json()
    wait_until(lambda: client.get(trained["status_url"]).json()["state"] == "ready", 120, what="the model")
    (server.data_dir / "models" / f"{trained['id']}.npz").write_bytes(b"corrupted on disk")
    bad = upload(client, media.clip, model=trained["id"]).json()
    good = upload(client, media.clip).json()
    bad_info = wait_job(client, bad["id"])
    assert bad_info["state"] == "failed" and bad_info["error"]
    assert str(server.data_dir) not in bad_info["error"], "errors do not reveal the server's paths"
    assert wait_job(client, good["id"])["state"] == "done"
    stream = asyncio.run(collect_stream(_stream_url(server, bad)))
    assert stream[-1]["state"] == "failed" and stream[-1]["error"] == bad_info["error"]
    assert client.get("/healthz").status_code == 200
    assert client.delete(f"/v1/models/{trained['id']}").status_code == 204
