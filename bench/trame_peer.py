"""Interactive peer: trame server-side remote rendering (VtkRemoteView) driven like a browser.

A trame app runs as a subprocess on 127.0.0.1 (a free port) and shows one volume in a
trame.widgets.vtk.VtkRemoteView: VTK renders on the server, every frame goes to the client as a
JPEG over the wslink WebSocket. A scripted client in this process speaks the browser's protocol
(wslink: msgpack-encoded JSON-RPC messages, chunked, on ws://host:port/ws) and makes the same
calls as trame's <vtk-remote-view> component (vtk.js vtkRemoteView / vtkViewStream):

  wslink.hello {secret}                        authenticate
  trame.state.get                              the view id (state key "viewId")
  viewport.image.push.observer.add [view]      subscribe the view to image pushes
  viewport.image.push.original.size [view, 800, 600]
  viewport.image.push.quality [view, 100, 1]   + viewport.image.push: the still image (warm-up)
  viewport.image.push.quality [view, 60, 1]    the component's interactive JPEG quality
  viewport.mouse.interaction {action, x, y, buttonLeft, ...}: a left-button drag, 'down' then
      moves (a triangle wave in x, 1 degree of trackball azimuth per move) at --hz for --seconds,
      then 'up'. Images come back as 'viewport.image.push.subscription' publications; while the
      button is down the server renders in its animation loop (at most 30 fps), one render per
      tick, with all the moves that arrived in the meantime.

Measured over the drag: frames per second delivered, and for each move event the time from
sending it to the arrival of the first image after it ("first image") and of the first image that
shows it ("shows it"). The second matters because vtkWebApplication encodes JPEGs in background
threads and pushes the newest *finished* one, usually that of the previous render (the push is
then flagged 'stale'). Which moves an image shows comes from the server's render log (number of
moves applied when each Render() started; both processes read CLOCK_MONOTONIC): an image shows
the render that ended last before it arrived, or the one before that when stale.

The peer, set up by vtk_peer.setup_vtk (the same mapper settings as bench/vtk_peer.py):
vtkFixedPointVolumeRayCastMapper, AutoAdjustSampleDistances 0, sample distance = smallest
spacing, 2 threads (mapper and vtkMultiThreader global maximum), our "grayscale" preset
(opacity (0,0) (25.5,0) (255,0.5), colour black to white, unit distance one voxel), perspective
camera from the first axisorbit keyframe, 800x600 offscreen render window (EGL without an X
display), vtkGenericRenderWindowInteractor + vtkInteractorStyleTrackballCamera.
Writes build/bench/trame_peer.csv (the figures) and trame_peer_frames.csv (every image).
"""

import argparse
import asyncio
import json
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
STILL_QUALITY, INTERACTIVE_QUALITY = 100, 60  # <vtk-remote-view> defaults (vtk.js vtkRemoteView)


def default_meta():
    return vtk_peer.MRICRON if vtk_peer.MRICRON.exists() else \
        ROOT / "data" / "invesalius_cranium_ct" / "meta.json"


def grayscale_tf(spacing):
    return {"opacity": [[0, 0.0], [25.5, 0.0], [255, 0.5]],
            "color": [[0, 0.0, 0.0, 0.0], [255, 1.0, 1.0, 1.0]],
            "unit_distance": min(spacing)}


# ---------------------------------------------------------------------------------------------
# The trame app (the subprocess)

def serve(meta_path, log_path):
    # trame parses sys.argv itself, with abbreviations: our --serve would read as its --server.
    sys.argv = sys.argv[:1]
    from trame.app import get_server
    from trame.ui.html import DivLayout
    from trame.widgets import vtk as vtk_widgets
    from vtkmodules.vtkInteractionStyle import vtkInteractorStyleTrackballCamera
    from vtkmodules.vtkRenderingUI import vtkGenericRenderWindowInteractor

    meta = json.loads(meta_path.read_text())
    dims, spacing = tuple(meta["dims"]), tuple(float(s) for s in meta["spacing_mm"])
    vol = np.fromfile(meta_path.parent / meta["raw_file"], np.uint8).reshape(dims[::-1])
    rw, ren, _ = vtk_peer.setup_vtk(vol, spacing, grayscale_tf(spacing), min(spacing), SIZE, THREADS)
    vtk_peer.vtk_set_camera(ren, vtk_peer.axisorbit_cameras(dims, spacing, 1)[0])
    iren = vtkGenericRenderWindowInteractor()
    iren.SetRenderWindow(rw)
    style = vtkInteractorStyleTrackballCamera()
    iren.SetInteractorStyle(style)
    iren.EnableRenderOff()  # only the image delivery renders (trame does this on view.update())
    iren.Enable()  # without Initialize(), which would render

    # Render log: when each render starts and ends, and how many drag moves the camera had seen
    # by then (the style turns the camera and fires InteractionEvent once per move while the
    # button is down; an observer of the interactor's MouseMoveEvent would miss them, as the
    # style grabs the focus on the button press).
    log = open(log_path, "w", buffering=1)
    moves, start = [0], [0.0]
    style.AddObserver("InteractionEvent", lambda *_: moves.__setitem__(0, moves[0] + 1))
    rw.AddObserver("StartEvent", lambda *_: start.__setitem__(0, time.monotonic()))
    rw.AddObserver("EndEvent", lambda *_: log.write(json.dumps(
        {"t0": start[0], "t1": time.monotonic(), "moves": moves[0]}) + "\n"))

    server = get_server(client_type="vue3")
    with DivLayout(server):
        vtk_widgets.VtkRemoteView(rw, ref="view", interactive_ratio=1)
    server.controller.on_server_ready.add(lambda **_: print(f"PORT {server.port}", flush=True))
    server.start(host="127.0.0.1", port=0, open_browser=False, show_connection_info=False,
                 timeout=0)


# ---------------------------------------------------------------------------------------------
# The scripted browser

class Wslink:
    """A wslink client: msgpack messages, chunked as wslink.chunking does it."""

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
        from wslink.chunking import generate_chunks
        import msgpack
        fut = asyncio.get_running_loop().create_future()
        self.pending[rpc_id] = fut
        msg = msgpack.packb({"wslink": "1.0", "id": rpc_id, "method": method, "args": args,
                             "kwargs": {}})
        for chunk in generate_chunks(msg, 4 << 20):
            await self.ws.send_bytes(chunk)
        return fut

    async def hello(self):
        r = await asyncio.wait_for(await self.send("system:c0:0", "wslink.hello",
                                                   [{"secret": SECRET}]), 30)
        self.client_id = r["clientID"]

    async def call(self, method, *args, wait=True):
        self.next_id += 1
        fut = await self.send(f"rpc:{self.client_id}:{self.next_id}", method, list(args))
        return await asyncio.wait_for(fut, 120) if wait else fut

    async def image_after(self, t, size=SIZE, timeout=120):
        """The first image of `size` that arrives after time t."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for im in self.images:
                if im["t"] > t and im["size"] == list(size):
                    return im
            await asyncio.sleep(0.01)
        raise TimeoutError("no image from the trame server")


def mouse(view, action, x, y=0.5):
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

            # The drag: x runs 0.1 -> 0.9 -> 0.1 ..., 4 pixels (1 degree of azimuth) per move.
            await c.call("viewport.image.push.quality", view, INTERACTIVE_QUALITY, 1)
            step, x, sent = 4 / SIZE[0], 0.5, []
            t0 = time.monotonic()
            await c.call("viewport.mouse.interaction", mouse(view, "down", x), wait=False)
            for k in range(1, int(seconds * hz) + 1):
                await asyncio.sleep(max(0.0, t0 + k / hz - time.monotonic()))
                if not 0.1 <= x + step <= 0.9:
                    step = -step
                x += step
                sent.append(time.monotonic())
                await c.call("viewport.mouse.interaction", mouse(view, "down", x), wait=False)
            t_up = time.monotonic()
            await c.call("viewport.mouse.interaction", mouse(view, "up", x), wait=False)
            await c.call("viewport.image.push.quality", view, STILL_QUALITY, 1)
            await c.call("viewport.image.push", {"view": view, "size": list(SIZE)})
            await c.image_after(t_up)
            c.reader.cancel()
            return {"first_image_s": still["t"] - t, "still": still["jpeg"], "t0": t0,
                    "t_up": t_up, "sent": sent,
                    "images": [im for im in c.images if t0 < im["t"] <= t_up]}


# ---------------------------------------------------------------------------------------------

def percentiles(values):
    q = np.percentile(values, [50, 95, 99]) if values else [float("nan")] * 3
    return dict(zip(("p50", "p95", "p99"), (float(v) for v in q)))


def analyse(run, renders):
    """Per image: which moves it shows; per move: the latency to the first image after it and to
    the first image that shows it (moves answered before the button went up)."""
    sent, images = run["sent"], run["images"]
    for im in images:
        done = [r for r in renders if r["t1"] < im["t"]]
        shown = done[-2 if im["stale"] else -1] if len(done) >= (2 if im["stale"] else 1) else None
        im["shows_moves"] = shown["moves"] if shown else 0
    first, shows = [], []
    for i, s in enumerate(sent):
        a = next((im["t"] for im in images if im["t"] > s), None)
        b = next((im["t"] for im in images if im["shows_moves"] > i), None)
        if a is not None:
            first.append((a - s) * 1000)
        if b is not None:
            shows.append((b - s) * 1000)
    return first, shows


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
    try:
        import trame  # noqa: F401
        import trame_vtk  # noqa: F401
    except ImportError as e:
        sys.exit(f"trame_peer: {e.name} is not installed: "
                 f"{sys.executable} -m pip install -r bench/requirements.txt")
    meta = json.loads(args.meta.read_text())
    me = shlex.join([".venv/bin/python", "bench/trame_peer.py", *sys.argv[1:]])
    print(f"trame_peer: {me}")

    OUT.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        log_path, out_path = Path(tmp) / "renders.jsonl", Path(tmp) / "server.log"
        with out_path.open("w") as out:
            proc = subprocess.Popen([sys.executable, __file__, "--serve", str(args.meta.resolve()),
                                     str(log_path)], stdout=out, stderr=subprocess.STDOUT)
        try:
            port = wait_port(proc, out_path)
            run = asyncio.run(drive(port, args.seconds, args.hz))
        except Exception:
            print(out_path.read_text()[-3000:], file=sys.stderr)
            raise
        finally:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        renders = [json.loads(line) for line in log_path.read_text().splitlines()]

    first, shows = analyse(run, renders)
    images, window = run["images"], run["t_up"] - run["t0"]
    ms = [(r["t1"] - r["t0"]) * 1000 for r in renders if run["t0"] < r["t0"] < run["t_up"]]
    lf, ls = percentiles(first), percentiles(shows)
    import trame_vtk
    import vtkmodules
    import wslink
    print(f"trame-vtk {trame_vtk.__version__}, wslink {wslink.__version__}, VTK "
          f"{vtkmodules.__version__}; {meta['name']} {'x'.join(map(str, meta['dims']))}, "
          f"{SIZE[0]}x{SIZE[1]}, {THREADS} threads, JPEG quality {INTERACTIVE_QUALITY}")
    print(f"  subscribe to first image: {run['first_image_s']:.1f} s")
    print(f"  drag: {len(run['sent'])} mouse moves in {window:.1f} s ({args.hz:g} Hz), "
          f"{len(images)} frames delivered: {len(images) / window:.2f} fps "
          f"({sum(im['stale'] for im in images)} flagged stale); "
          f"server Render() median {statistics.median(ms):.0f} ms over {len(ms)} renders")
    print(f"  move-to-first-image latency ms: p50 {lf['p50']:.0f}  p95 {lf['p95']:.0f}  "
          f"p99 {lf['p99']:.0f}  ({len(first)} moves)")
    print(f"  move-to-image-showing-it latency ms: p50 {ls['p50']:.0f}  p95 {ls['p95']:.0f}  "
          f"p99 {ls['p99']:.0f}  ({len(shows)} moves)")
    row = {"dataset": meta["name"], "width": SIZE[0], "height": SIZE[1], "threads": THREADS,
           "seconds": round(window, 3), "moves": len(run["sent"]), "frames": len(images),
           "fps": len(images) / window, "render_ms_median": statistics.median(ms),
           **{f"first_image_{k}_ms": v for k, v in lf.items()},
           **{f"shows_move_{k}_ms": v for k, v in ls.items()}, "command": me}
    write_csv(OUT / "trame_peer.csv", [row], list(row))
    frames = [{"frame": i, "arrival_s": im["t"] - run["t0"], "jpeg_bytes": im["bytes"],
               "stale": int(im["stale"]), "shows_moves": im["shows_moves"]}
              for i, im in enumerate(images)]
    write_csv(OUT / "trame_peer_frames.csv", frames, list(frames[0]) if frames else ["frame"])
    print(f"  {OUT / 'trame_peer.csv'}, {OUT / 'trame_peer_frames.csv'}")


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


if __name__ == "__main__":
    main()
