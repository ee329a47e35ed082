"""A fuzz target for the REST requests' bodies and query strings (issue 16), the gateway's other
decoder of what arrives on its socket: the requests the browser client sends (client-web/src/
api.ts: snapshots, flight paths saved and renamed, offline jobs) and an ingestion, recorded as
they go out, then sent mutated by fuzz.py (JSON values made extreme, repeated or dropped; raw
bytes). Every answer must be a success or a coded error, never a 500 nor a traceback in the log;
afterwards the recorded snapshots still succeed. test_fuzz_gateway.py says what the targets
share."""
from __future__ import annotations

import json
from urllib.parse import quote

import httpx

import fuzz
from gateway_served import LogWatch, served

CAMERA = {"eye": [40, 30, 20], "center": [6, 5, 6], "up": [0, 0, 1], "fov": 30}
TF = {"opacity": [[0, 0], [60, 0.1], [255, 0.9]],
      "color": [[0, 0, 0, 0], [128, 1, 0.5, 0.2], [255, 1, 1, 1]]}
SNAPSHOT = "/api/v1/datasets/ct/snapshot"
SNAPSHOT_QUERY = ("azimuth=30&elevation=20&distance=3&fov=30&width=64&height=48&format=jpeg"
                  "&quality=80&tf=bone&mode=mip&step=0.5&shading=true")
JSON = {"content-type": "application/json"}
# Jobs the mutants ask for are kept cheap: the cluster renders them while the fuzzing goes on.
JOB_MAX_PIXELS = 2_000_000
# Within the body limit (Config.max_body_bytes): beyond it the gateway answers 413 before
# reading and closes, which a client still sending sees as a reset (the limit has its own tests).
MAX_BODY = 4 << 20


def capture_requests(client: httpx.Client) -> list[tuple[str, str, bytes]]:
    """(method, path with query, body) of each request, as it went out; each succeeded."""
    sent: list[httpx.Request] = []
    client.event_hooks["request"] = [sent.append]
    path = {"name": "orbit", "dataset": "ct", "keyframes": [
        {"t": 0, "camera": CAMERA}, {"t": 1.5, "camera": {**CAMERA, "eye": [30, 40, 20]}}]}
    try:
        saved = client.post("/api/v1/flightpaths", json=path)
        answers = [
            saved,
            client.post(SNAPSHOT, json={"camera": CAMERA, "tf": TF, "format": "png", "width": 64,
                                        "height": 48, "shading": True}),
            client.get(f"{SNAPSHOT}?{SNAPSHOT_QUERY}"),
            client.patch(f"/api/v1/flightpaths/{saved.json()['id']}", json={"name": "orbit two"}),
            client.post("/api/v1/jobs", json={"path": "axisorbit", "dataset": "ct", "width": 32,
                                              "height": 24, "fps": 2, "tf": TF,
                                              "settings": {"shading": False}}),
            client.post("/api/v1/ingestions", json={"name": "cube", "inputs": ["raw/cube.raw"],
                                                    "dims": [8, 8, 8], "dtype": "uint8",
                                                    "spacing": [1, 1, 2]}),
        ]
    finally:
        client.event_hooks["request"] = []
    assert all(r.is_success for r in answers), [(r.url.path, r.status_code, r.text) for r in answers]
    return [(r.method, r.url.path + (f"?{r.url.query.decode()}" if r.url.query else ""), r.read())
            for r in sent]


def problem(r: httpx.Response) -> str | None:
    """What is wrong with an answer: a 500 (a bug), no coded error, or a frame the cluster never
    answered (it refuses what it cannot decode in silence: the gateway must refuse it first)."""
    if r.is_success:
        return None
    try:
        e = r.json()["error"]
        coded = isinstance(e["code"], str) and isinstance(e["message"], str) and e["message"]
    except (ValueError, KeyError, TypeError):
        coded = False
    if r.status_code == 500 or not coded or "did not answer" in e["message"]:
        return f"{r.status_code}: {r.text[:200]!r}"
    return None


def test_mutated_request_bodies_get_a_coded_error(tmp_path):
    with served(tmp_path, job_max_pixels=JOB_MAX_PIXELS) as gw, \
            httpx.Client(base_url=gw.url, timeout=60) as client:
        raw = tmp_path / "data" / "raw"  # an ingestion's input
        raw.mkdir()
        (raw / "cube.raw").write_bytes(bytes(range(64)) * 8)
        fuzz_requests(client, gw.log)


def fuzz_requests(client: httpx.Client, watch: LogWatch) -> None:
    captured = capture_requests(client)
    bodies = [(method, path, body) for method, path, body in captured if body]
    bodied = fuzz.Mutator([body for _, _, body in bodies], fuzz.seed(), max_size=MAX_BODY,
                          structure="json")
    queries = fuzz.Mutator([path.partition("?")[2].encode() for _, path, _ in captured if "?" in path],
                           fuzz.seed(), max_size=1 << 12, structure="bytes")
    failures = []
    for i in range(fuzz.iterations(300)):
        logged, mutator = len(watch.records), queries if i % 4 == 3 else bodied
        try:
            if mutator is queries:
                # What can go on a request line: any byte, percent-encoded where it must be.
                query = quote(queries.mutant(i)[1], safe="&=+,;:/%?!*'()~@$")
                why = problem(client.get(f"{SNAPSHOT}?{query}"))
            else:
                original, body = bodied.mutant(i)
                method, path, _ = bodies[original]
                why = problem(client.request(method, path, content=body, headers=JSON))
        except httpx.TransportError as e:  # e.g. a reset: uvicorn drops the connection after a 500
            why = f"the connection failed ({e!r})"
        why = "; ".join(filter(None, [why, *watch.problems(logged)]))
        if why:
            failures.append(mutator.describe(i, why))
    for method, path, body in captured[1:3]:  # the snapshots (the path was renamed, the job queued)
        assert client.request(method, path, content=body, headers=JSON).is_success
    assert not failures, f"{len(failures)} failing cases:\n" + "\n".join(failures[:20])
    assert not watch.problems()


# What the target found, each a 500 (an exception the gateway did not expect) or a 503 (no answer
# from the cluster) before its fix.
HUGE = "9" * 400  # an integer beyond the floats: JSON sets no limit on digits
CAM = json.dumps(CAMERA)
FOUND = {
    "a transfer function point beyond the floats": ("post", SNAPSHOT,
        '{"camera": %s, "tf": {"opacity": [[0, 0], [%s, 1]], "color": [[0, 1, 1, 1]]}}' % (CAM, HUGE)),
    "a unit distance beyond the floats": ("post", SNAPSHOT,
        '{"camera": %s, "tf": {"opacity": [[0, 0]], "color": [[0, 1, 1, 1]], "unit_distance": %s}}'
        % (CAM, HUGE)),
    # Finite in JSON, infinite as the 32-bit floats the cluster takes: no answer, a 503 after 10 s.
    "a transfer function point beyond 32-bit floats": ("post", SNAPSHOT,
        '{"camera": %s, "tf": {"opacity": [[-1e308, 0], [60, 1]], "color": [[0, 1, 1, 1]]}}' % CAM),
    "a clip plane beyond 32-bit floats": ("post", SNAPSHOT,
        '{"camera": %s, "clip": {"normal": [1e300, 0, 0], "offset": 0}}' % CAM),
    "a camera beyond 32-bit floats": ("post", SNAPSHOT,
        '{"camera": {"eye": [1e39, 30, 20], "center": [6, 5, 6], "up": [0, 0, 1]}}'),
    "a lone surrogate quoted in the error": ("post", "/api/v1/jobs",
        '{"path": "axisorbit", "dataset": "\\ud800"}'),
    "a lone surrogate in a new path's name": ("post", "/api/v1/flightpaths",
        '{"name": "\\ud800", "keyframes": [{"t": 0, "camera": %s}]}' % CAM),
    "a lone surrogate in a new name": ("patch", "/api/v1/flightpaths/{saved}", '{"name": "a\\udfff"}'),
}


def test_what_the_fuzzing_found_gets_a_400(tmp_path):
    with served(tmp_path, frame_timeout_s=2) as gw, httpx.Client(base_url=gw.url, timeout=60) as client:
        saved = client.post("/api/v1/flightpaths", json={"name": "orbit", "keyframes": [{"t": 0, "camera": CAMERA}]})
        for what, (method, path, body) in FOUND.items():
            r = client.request(method, path.format(saved=saved.json()["id"]), content=body, headers=JSON)
            assert (r.status_code, r.json()["error"]["code"]) == (400, "invalid_request"), (what, r.text)
        assert not gw.log.problems()
