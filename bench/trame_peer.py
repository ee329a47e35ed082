"""Interactive peer: trame server-side remote rendering (VtkRemoteView), driven like a browser.

A trame app runs as a subprocess on 127.0.0.1 (a free port picked by the OS) and shows one volume
in a trame.widgets.vtk.VtkRemoteView: VTK renders on the server and each frame goes to the client
as a JPEG over the wslink WebSocket. A scripted client in this process speaks the browser's
protocol (wslink: msgpack-encoded JSON-RPC messages, chunked, on ws://host:port/ws) and makes the
calls that trame's <vtk-remote-view> component makes (vtk.js vtkRemoteView / vtkViewStream):

  wslink.hello [{secret}]                       authenticate (trame's default key)
  trame.state.get                               the view id (state key "viewId")
  viewport.image.push.observer.add [view]       subscribe the view to image pushes
  viewport.image.push.original.size [view, 800, 600]
  viewport.image.push.quality [view, 100, 1]    then viewport.image.push: the still image
  viewport.image.push.quality [view, 60, 1]     the component's interactive JPEG quality
  viewport.mouse.interaction {view, action, x, y, buttonLeft, ...}: a left-button drag, 'down'
      then moves (x a triangle wave, 4 pixels = 1 degree of trackball azimuth per move) at --hz
      for --seconds, then 'up'. (A browser sends at most 30 moves/s: vtk.js throttles them.)
Images come back as 'viewport.image.push.subscription' publications. While the button is down
the server renders in its animation loop (at most 30 fps): one Render() per tick, with all the
moves that arrived meanwhile.

Measured over the drag: frames delivered per second, and for every move the time from sending it
to the arrival of (a) the first image after it and (b) the first image that shows it. They differ
because vtkWebApplication encodes JPEGs in background threads and pushes the newest *finished*
one, which is that of the previous render (the push is flagged 'stale'). What an image shows
comes from the server's render log: for each Render() its start and end and the number of moves
the camera had taken by then (both processes read CLOCK_MONOTONIC). An image shows the render
that ended last before it arrived, or, when stale, the one before that.

The peer is set up by vtk_peer.setup_vtk, the mapper settings of bench/vtk_peer.py:
vtkFixedPointVolumeRayCastMapper, AutoAdjustSampleDistances 0, sample distance = smallest
spacing, 2 threads (mapper and vtkMultiThreader global maximum), our "grayscale" preset (opacity
(0,0) (25.5,0) (255,0.5), colour black to white, unit distance one voxel), perspective camera of
the first axisorbit keyframe, 800x600 offscreen render window (EGL when there is no X display),
vtkGenericRenderWindowInteractor with vtkInteractorStyleTrackballCamera.
Writes build/bench/trame_peer.csv (the figures), trame_peer_frames.csv (every frame of the drag),
trame_peer_still.jpg and trame_peer_drag.jpg (the still image and the last frame of the drag).
"""

import argparse
import asyncio
import importlib.util
import json
import os
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from common import OUT, ROOT, write_csv
import vtk_peer  # also picks EGL when there is no X display

SIZE = (800, 600)
THREADS = 2
SECRET = "wslink-secret"  # trame's default authentication key
IMAGE_TOPIC = "viewport.image.push.subscription"
STILL_QUALITY, INTERACTIVE_QUALITY = 100, 60  # <vtk-remote-view>'s defaults (vtk.js)


def default_meta():
    return vtk_peer.MRICRON if vtk_peer.MRICRON.exists() else \
        ROOT / "data" / "invesalius_cranium_ct" / "meta.json"


def grayscale_tf(spacing):
    """Our "grayscale" preset for 8-bit data, in the JSON form vtk_peer.setup_vtk takes."""
    return {"opacity": [[0, 0.0], [25.5, 0.0], [255, 0.5]],
            "color": [[0, 0.0, 0.0, 0.0], [255, 1.0, 1.0, 1.0]],
            "unit_distance": min(spacing)}


# ---------------------------------------------------------------------------------------------
# The trame app (the subprocess)

def serve(meta_path, log_path):
    # trame parses sys.argv itself and takes abbreviations: our --serve would be its --server.
    sys.argv = sys.argv[:1]
    from trame.app import get_server
    from trame.ui.html import DivLayout
    from trame.widgets import vtk as vtk_widgets
    from vtkmodules.vtkInteractionStyle import vtkInteractorStyleTrackballCamera
    from vtkmodules.vtkRenderingUI import vtkGenericRenderWindowInteractor

    meta = json.loads(meta_path.read_text())
    dims, spacing = tuple(meta["dims"]), tuple(float(s) for s in meta["spacing_mm"])
    vol = np.fromfile(meta_path.parent / meta["raw_file"], np.uint8).reshape(dims[::-1])
    rw, ren, _ = vtk_peer.setup_vtk(vol, spacing, grayscale_tf(spacing), min(spacing), SIZE,
                                    THREADS)
    vtk_peer.vtk_set_camera(ren, vtk_peer.axisorbit_cameras(dims, spacing, 1)[0])
    iren = vtkGenericRenderWindowInteractor()
    iren.SetRenderWindow(rw)
    style = vtkInteractorStyleTrackballCamera()
    iren.SetInteractorStyle(style)
    iren.EnableRenderOff()  # only the image delivery renders (as trame's view.update() sets it)
    iren.Enable()  # Initialize() would also render

    # The render log. The style turns the camera and fires InteractionEvent once per move while
    # the button is down (an observer of the interactor's MouseMoveEvent would miss those moves:
    # the style grabs the focus on the button press).
    log = open(log_path, "w", buffering=1)
    moves, render = 0, {}

    def on_move(*_):
        nonlocal moves
        moves += 1

    def on_render_start(*_):
        render.update(t0=time.monotonic(), moves=moves)

    def on_render_end(*_):
        log.write(json.dumps({**render, "t1": time.monotonic()}) + "\n")

    style.AddObserver("InteractionEvent", on_move)
    rw.AddObserver("StartEvent", on_render_start)
    rw.AddObserver("EndEvent", on_render_end)

    server = get_server()
    with DivLayout(server):
        vtk_widgets.VtkRemoteView(rw, ref="view", interactive_ratio=1)
    server.controller.on_server_ready.add(lambda **_: print(f"PORT {server.port}", flush=True))
    server.start(host="127.0.0.1", port=0, open_browser=False, show_connection_info=False,
                 timeout=0)


# ---------------------------------------------------------------------------------------------
# The scripted browser

class Wslink:
    """A wslink client: msgpack messages, chunked by wslink's own chunking code."""

    def __init__(self, ws):
        from wslink.chunking import UnChunker
        self.ws, self.unchunker = ws, UnChunker()
        self.unchunker.set_max_message_size(1 << 30)
        self.pending, self.images, self.next_id, self.client_id = {}, [], 0, None
        self.reader = asyncio.create_task(self.read())

    async def read(self):
        import aiohttp
        async for msg in self.ws:
            if msg.type != aiohttp.WSMsgType.BINARY:
                continue
            m = self.unchunker.process_chunk(msg.data)
            if m is None:
                continue
            if m["id"].startswith(f"publish:{IMAGE_TOPIC}:"):
                r = m["result"]
                self.images.append({"t": time.monotonic(), "jpeg": r["image"],
                                    "stale": bool(r["stale"]), "size": list(r["size"])})
            elif m["id"] in self.pending:
                fut = self.pending.pop(m["id"])
                if "error" in m:
                    fut.set_exception(RuntimeError(f"{m['id']}: {m['error']}"))
                else:
                    fut.set_result(m.get("result"))

    async def send(self, rpc_id, method, args):
        """Sends one message; returns the future of its reply."""
        import msgpack
        from wslink.chunking import generate_chunks
        fut = asyncio.get_running_loop().create_future()
        self.pending[rpc_id] = fut
        msg = msgpack.packb({"wslink": "1.0", "id": rpc_id, "method": method, "args": args,
                             "kwargs": {}})
        for chunk in generate_chunks(msg, 4 << 20):
            await self.ws.send_bytes(chunk)
        return fut

    async def hello(self):
        fut = await self.send("system:c0:0", "wslink.hello", [{"secret": SECRET}])
        self.client_id = (await asyncio.wait_for(fut, 30))["clientID"]

    async def call(self, method, *args):
        return await asyncio.wait_for(await self.post(method, *args), 120)

    async def post(self, method, *args):
        """A call without waiting for its reply (as the browser sends mouse events)."""
        self.next_id += 1
        return await self.send(f"rpc:{self.client_id}:{self.next_id}", method, list(args))

    async def image_after(self, t, timeout=120):
        """The first full-size image that arrives after time t."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for im in self.images:
                if im["t"] > t and im["size"] == list(SIZE):
                    return im
            await asyncio.sleep(0.01)
        raise TimeoutError("no image from the trame server")


def mouse(view, action, x, y=0.5):
    """A viewport.mouse.interaction event as vtk.js's remote mouse style sends it (x, y in 0..1;
    action 'down' while a button is held)."""
    return {"view": view, "action": action, "x": x, "y": y, "buttonLeft": int(action == "down"),
            "buttonMiddle": 0, "buttonRight": 0, "shiftKey": 0, "ctrlKey": 0, "altKey": 0,
            "metaKey": 0}


async def drive(port, seconds, hz):
    import aiohttp
    async with aiohttp.ClientSession() as http:
        async with http.ws_connect(f"ws://127.0.0.1:{port}/ws", max_msg_size=0) as ws:
            c = Wslink(ws)
            await c.hello()
            view = (await c.call("trame.state.get"))["state"]["viewId"]
            t = time.monotonic()
            await c.call("viewport.image.push.observer.add", view)
            await c.call("viewport.image.push.original.size", view, *SIZE)
            await c.call("viewport.image.push.quality", view, STILL_QUALITY, 1)
            await c.call("viewport.image.push", {"view": view, "size": list(SIZE)})
            still = await c.image_after(t)

            await c.call("viewport.image.push.quality", view, INTERACTIVE_QUALITY, 1)
            step, x, sent = 4 / SIZE[0], 0.5, []
            t0 = time.monotonic()
            replies = [await c.post("viewport.mouse.interaction", mouse(view, "down", x))]
            for k in range(1, int(seconds * hz) + 1):
                await asyncio.sleep(max(0.0, t0 + k / hz - time.monotonic()))
                if not 0.1 <= x + step <= 0.9:
                    step = -step
                x += step
                sent.append(time.monotonic())
                replies.append(await c.post("viewport.mouse.interaction", mouse(view, "down", x)))
            t_up = time.monotonic()
            replies.append(await c.post("viewport.mouse.interaction", mouse(view, "up", x)))
            await asyncio.wait_for(asyncio.gather(*replies), 120)  # raises if a move failed
            await c.call("viewport.image.push.quality", view, STILL_QUALITY, 1)
            c.reader.cancel()
            return {"first_image_s": still["t"] - t, "still": still["jpeg"], "t0": t0,
                    "t_up": t_up, "sent": sent,
                    "images": [im for im in c.images if t0 < im["t"] <= t_up]}


# ---------------------------------------------------------------------------------------------

def percentiles(values):
    q = np.percentile(values, [50, 95, 99]) if values else [float("nan")] * 3
    return dict(zip(("p50", "p95", "p99"), (float(v) for v in q)))


def latencies(run, renders):
    """Sets each image's shows_moves (moves its camera had taken); returns, in ms, per move the
    latency to the first image after it and to the first image showing it (moves answered by an
    image before the button went up)."""
    sent, images = run["sent"], run["images"]
    for im in images:
        done = [r for r in renders if r["t1"] < im["t"]]
        back = 2 if im["stale"] else 1
        im["shows_moves"] = done[-back]["moves"] if len(done) >= back else 0
    first, shows = [], []
    for i, s in enumerate(sent):
        a = next((im["t"] for im in images if im["t"] > s), None)
        b = next((im["t"] for im in images if im["shows_moves"] > i), None)
        if a is not None:
            first.append((a - s) * 1000)
        if b is not None:
            shows.append((b - s) * 1000)
    return first, shows


def wait_port(proc, out_path, timeout=120):
    """The port the trame server prints once it listens."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for line in out_path.read_text().splitlines():
            if line.startswith("PORT "):
                return int(line.split()[1])
        if proc.poll() is not None:
            raise RuntimeError(f"the trame server exited with status {proc.returncode}")
        time.sleep(0.1)
    raise TimeoutError("the trame server did not start")


def run_peer(meta_path, seconds, hz):
    """Starts the trame server, drives it, stops it; returns (drag, render log)."""
    with tempfile.TemporaryDirectory() as tmp:
        log_path, out_path = Path(tmp) / "renders.jsonl", Path(tmp) / "server.log"
        with out_path.open("w") as out:
            proc = subprocess.Popen([sys.executable, __file__, "--serve", str(meta_path),
                                     str(log_path)], stdout=out, stderr=subprocess.STDOUT)
        try:
            drag = asyncio.run(drive(wait_port(proc, out_path), seconds, hz))
        except Exception:
            print("trame server output:\n" + out_path.read_text()[-3000:], file=sys.stderr)
            raise
        finally:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        return drag, [json.loads(line) for line in log_path.read_text().splitlines()]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--meta", type=Path, default=default_meta(),
                    help="volume meta.json (default: ../shared/data/mricron_ch2better_t1, else "
                         "data/invesalius_cranium_ct)")
    ap.add_argument("--seconds", type=float, default=10, help="length of the drag (10)")
    ap.add_argument("--hz", type=float, default=60, help="mouse moves per second (60)")
    ap.add_argument("--serve", nargs=2, metavar=("META", "LOG"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.serve:
        return serve(Path(args.serve[0]), Path(args.serve[1]))
    missing = [m for m in ("trame", "trame_vtk") if importlib.util.find_spec(m) is None]
    if missing:
        sys.exit(f"trame_peer: not installed: {', '.join(missing)}; run "
                 f"{sys.executable} -m pip install -r {ROOT / 'bench' / 'requirements.txt'}")
    meta = json.loads(args.meta.read_text())
    if meta.get("dtype", "uint8") != "uint8":
        sys.exit(f"trame_peer: {args.meta} is {meta['dtype']}; this benchmark takes uint8 volumes")
    me = shlex.join([".venv/bin/python", "bench/trame_peer.py", *sys.argv[1:]])
    print(f"trame_peer: {me}")
    OUT.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()[0]  # the machine may be shared: note how busy it was

    drag, renders = run_peer(args.meta.resolve(), args.seconds, args.hz)
    first, shows = latencies(drag, renders)
    images, window = drag["images"], drag["t_up"] - drag["t0"]
    fps = len(images) / window
    render_ms = statistics.median((r["t1"] - r["t0"]) * 1000 for r in renders
                                  if drag["t0"] < r["t0"] < drag["t_up"])
    lf, ls = percentiles(first), percentiles(shows)

    import trame_vtk
    import vtkmodules
    import wslink
    print(f"trame-vtk {trame_vtk.__version__}, wslink {wslink.__version__}, VTK "
          f"{vtkmodules.__version__}; {meta['name']} {'x'.join(map(str, meta['dims']))}, "
          f"{SIZE[0]}x{SIZE[1]}, {THREADS} threads, JPEG quality {INTERACTIVE_QUALITY} while "
          f"dragging; load average before the run {load:.2f} on {os.cpu_count()} cores")
    print(f"  subscribe to first still image: {drag['first_image_s']:.2f} s")
    print(f"  drag: {len(drag['sent'])} mouse moves in {window:.1f} s ({args.hz:g} Hz), "
          f"{len(images)} frames delivered = {fps:.2f} fps "
          f"({sum(im['stale'] for im in images)} pushed stale); server Render() median "
          f"{render_ms:.0f} ms")
    for name, q, n in (("first image after it", lf, len(first)),
                       ("first image showing it", ls, len(shows))):
        print(f"  latency move -> {name}, ms: p50 {q['p50']:.0f}  p95 {q['p95']:.0f}  "
              f"p99 {q['p99']:.0f}  ({n} moves)")

    row = {"dataset": meta["name"], "width": SIZE[0], "height": SIZE[1], "threads": THREADS,
           "seconds": round(window, 3), "moves": len(drag["sent"]), "frames": len(images),
           "fps": round(fps, 3), "render_ms_median": round(render_ms, 1),
           **{f"first_image_{k}_ms": round(v, 1) for k, v in lf.items()},
           **{f"shows_move_{k}_ms": round(v, 1) for k, v in ls.items()},
           "load_average": load, "command": me}
    write_csv(OUT / "trame_peer.csv", [row], list(row))
    frames = [{"frame": i, "arrival_s": round(im["t"] - drag["t0"], 4),
               "jpeg_bytes": len(im["jpeg"]), "stale": int(im["stale"]),
               "shows_moves": im["shows_moves"]} for i, im in enumerate(images)]
    write_csv(OUT / "trame_peer_frames.csv", frames,
              ["frame", "arrival_s", "jpeg_bytes", "stale", "shows_moves"])
    (OUT / "trame_peer_still.jpg").write_bytes(drag["still"])
    if images:
        (OUT / "trame_peer_drag.jpg").write_bytes(images[-1]["jpeg"])
    print(f"  wrote {OUT.relative_to(ROOT)}/trame_peer.csv, trame_peer_frames.csv, "
          f"trame_peer_still.jpg, trame_peer_drag.jpg")
    print(f"reproduce with: {me}")


if __name__ == "__main__":
    main()
