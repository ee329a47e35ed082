"""Side by side against a peer: VTK's CPU ray caster vtkFixedPointVolumeRayCastMapper.

For each dataset (the synthetic 256^3 blobs and the largest real volume) both renderers draw the
same frames of the axisorbit suite: same volume, same image size, same sample distance, same
transfer function and camera as far as the two APIs allow, same thread count. Printed per dataset:
the median frame time of each, the ratio VTK/ours, and the PSNR between the two images of each
frame (to show that both render the same thing). Every figure comes with the command that
reproduces it. Images go to build/bench/vtk_peer/.

How the peer is set up (see setup_vtk below for the code):
  - vtkImageData: origin 0, spacing = ours, dims = ours, uint8 scalars, X fastest (the same bytes
    our renderer reads; the blobs volume is regenerated in numpy and checked to be byte-identical
    to our C++ generator, see blobs_volume / verify_blobs).
  - vtkVolumeProperty: vtkPiecewiseFunction / vtkColorTransferFunction with the same control
    points as our transfer-function JSON, ScalarOpacityUnitDistance = our unit_distance,
    linear interpolation, shading off, independent components.
  - vtkFixedPointVolumeRayCastMapper: SampleDistance = InteractiveSampleDistance = step * min
    spacing, AutoAdjustSampleDistances 0, Image/Minimum/MaximumImageSampleDistance 1,
    LockSampleDistanceToInputSpacing 0, IntermixIntersectingGeometry 0 (there is no geometry;
    it would only read back the depth buffer), cropping off, NumberOfThreads = threads and
    vtkMultiThreader global maximum = threads.
  - vtkCamera: position, focal point, view up and (vertical) view angle equal to ours,
    perspective; clipping range from ResetCameraClippingRange (covers the whole volume).
  - vtkRenderWindow: offscreen (SetOffScreenRendering 1; the PyPI wheel picks EGL, Mesa llvmpipe,
    when there is no X display), size = ours, no multisampling, background black.
  - Early termination: the fixed-point mapper stops a ray when the remaining opacity, in 15-bit
    fixed point, drops below 0xff, i.e. at opacity 1 - 255/32768 = 0.9922
    (VTKKWRCHelper_CompositeColorAndCheckEarlyTermination in vtkFixedPointVolumeRayCastHelper.h);
    ours gets --ert 0.9922.
  - Timing: interleaved rounds (--rounds, 5). In each round our CLI renders the frames
    (--suite axisorbit --repeat 2: the first render of each frame is its warm-up and is dropped;
    frame time = the `ms` field of --stats), then the peer renders the same frames once each
    (frame time = wall time of Render(): ray casting plus blitting the 800x600 image through
    GL; the mapper's own GetTimeToDraw() is printed too). The peer is set up once per dataset
    and renders each camera once as a warm-up in the first round (volume upload, min/max
    volume for space leaping, transfer-function tables), not timed. Medians over all rounds.
"""

import argparse
import ctypes
import ctypes.util
import json
import math
import os
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RENDER = ROOT / "build" / "bin" / "rendasunder-render"
OUT = ROOT / "build" / "bench" / "vtk_peer"
MRICRON = ROOT.parent / "shared" / "data" / "mricron_ch2better_t1" / "meta.json"
FP_ERT = 1 - 0xFF / 32768  # VTK fixed-point early termination: remaining opacity < 0xff / 2^15

# Without an X display the VTK wheel would first try X, warn, then fall back to EGL: go to EGL.
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

f32 = np.float32


# ---------------------------------------------------------------------------------------------
# The synthetic blobs volume, as server/core/volume.cpp fill_blobs makes it.

_libm = ctypes.CDLL(ctypes.util.find_library("m"))
_libm.expf.restype = ctypes.c_float
_libm.expf.argtypes = [ctypes.c_float]
_libm.fmaf.restype = ctypes.c_float
_libm.fmaf.argtypes = [ctypes.c_float] * 3
_M64 = (1 << 64) - 1


class SplitMix:
    def __init__(self, seed):
        self.s = seed

    def next(self):
        self.s = (self.s + 0x9E3779B97F4A7C15) & _M64
        z = self.s
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _M64
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _M64
        return z ^ (z >> 31)

    def uniform(self):
        return f32(self.next() >> 40) / f32(1 << 24)


def blobs_volume(dims):
    """uint8 array [z, y, x], byte-identical to `--synthetic blobs:X x Y x Z`.

    The C++ is built with -O3 -march=native and GCC's default -ffp-contract=fast, so every
    a*b+c in fill_blobs is a fused multiply-add: fmaf from libm for the scalars, and float64
    (the product of two floats is exact there) rounded to float32 for the arrays. std::exp(float)
    is glibc's expf, called through ctypes.
    """
    def fma(a, b, c):
        return f32(_libm.fmaf(float(a), float(b), float(c)))

    rng = SplitMix(12345)
    blobs = []
    for _ in range(12):
        amp = fma(0.65, rng.uniform(), 0.35)
        sigma = fma(0.10, rng.uniform(), 0.05)
        g = []
        for a in range(3):
            c = fma(0.6, rng.uniform(), 0.2)
            n = dims[a]
            u = (np.arange(n, dtype=f32) / f32(max(n - 1, 1)) - c) / sigma
            arg = (f32(-0.5) * u) * u
            g.append(np.array([_libm.expf(float(x)) for x in arg], dtype=f32))
        blobs.append((amp, g))
    nx, ny, nz = dims
    row = np.zeros((nz, ny, nx), f32)
    for amp, (gx, gy, gz) in blobs:
        wyz = (amp * gy)[None, :] * gz[:, None]  # (amp * g1[y]) * g2[z], float32
        wyz = np.where(wyz < f32(1e-4), f32(0), wyz).astype(f32)  # skipped blob: row unchanged
        row = (wyz[:, :, None].astype(np.float64) * gx.astype(np.float64) + row).astype(f32)
    v = np.minimum(f32(255), (row.astype(np.float64) * 255.0 + 0.5).astype(f32))
    return v.astype(np.uint8)


def verify_blobs(raw_path, n, workdir):
    """Renders --synthetic blobs:N and our numpy copy through --raw with a transfer function whose
    colour alternates with every voxel value, so a single differing voxel changes pixels.
    Returns (identical, commands)."""
    tf = {"opacity": [[0, 0.0], [1, 0.03], [255, 0.03]],
          "color": [[v, float(v % 2 == 0), float(v % 2 == 1), (v % 3) / 2] for v in range(256)]}
    tf_path = Path(workdir) / "alternating_tf.json"
    tf_path.write_text(json.dumps(tf))
    same, cmds = True, []
    for orbit in (["30", "20", "2"], ["120", "-30", "2"]):
        common = ["--orbit", *orbit, "--size", "200x150", "--tf", str(tf_path), "--ert", "1"]
        a = Path(workdir) / "verify_synthetic.png"
        b = Path(workdir) / "verify_numpy.png"
        c1 = [str(RENDER), "--synthetic", f"blobs:{n}", *common, "--out", str(a)]
        c2 = [str(RENDER), "--raw", str(raw_path), "--dims", str(n), str(n), str(n), "--bits", "8",
              *common, "--out", str(b)]
        for c in (c1, c2):
            subprocess.run(c, check=True, capture_output=True)
            cmds.append(c)
        same = same and a.read_bytes() == b.read_bytes()
    return same, cmds


# ---------------------------------------------------------------------------------------------
# Cameras: the axisorbit suite as our CLI reads it (server/core/flight_path.cpp, render_main.cpp).

def axisorbit_cameras(dims, spacing, frames):
    fp = json.loads((ROOT / "flightpaths" / "axisorbit.json").read_text())
    assert fp["space"] == "volume"
    k = fp["keyframes"]
    hi = np.array([(d - 1) * s for d, s in zip(dims, spacing)], np.float64)
    half = hi / 2
    centre = hi / 2
    half_diag = float(np.linalg.norm(hi)) / 2
    n = min(frames, len(k)) if frames > 0 else len(k)
    cams = []
    for i in range(n):
        j = 0 if n == 1 else i * (len(k) - 1) // (n - 1)
        kf = k[j]
        c = centre + np.array(kf["center"]) * half
        d = np.array(kf["eye_dir"], np.float64)
        eye = c + d / np.linalg.norm(d) * (kf["distance"] * half_diag)
        cams.append({"eye": eye, "center": c, "up": np.array(kf["up"], np.float64),
                     "fov": fp.get("fov", 30.0)})
    return cams


# ---------------------------------------------------------------------------------------------
# Transfer functions (our JSON format); the same points go into VTK.

def transfer_function(value_max, unit_distance):
    """viridis colours over [0, value_max], clear below a tenth, then an opacity ramp to 0.5."""
    m = float(value_max)
    viridis = [(0, 0.267, 0.005, 0.329), (0.25, 0.229, 0.322, 0.546), (0.5, 0.128, 0.567, 0.551),
               (0.75, 0.369, 0.789, 0.383), (1, 0.993, 0.906, 0.144)]
    return {"opacity": [[0, 0.0], [0.1 * m, 0.0], [m, 0.5]],
            "color": [[t * m, r, g, b] for t, r, g, b in viridis],
            "unit_distance": unit_distance}


# ---------------------------------------------------------------------------------------------
# VTK

def setup_vtk(vol, spacing, tf, step_world, size, threads):
    import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (render window / display helper overrides)
    import vtkmodules.vtkRenderingVolumeOpenGL2  # noqa: F401
    from vtkmodules.util.numpy_support import numpy_to_vtk
    from vtkmodules.vtkCommonCore import vtkMultiThreader
    from vtkmodules.vtkCommonDataModel import vtkImageData, vtkPiecewiseFunction
    from vtkmodules.vtkRenderingCore import (vtkColorTransferFunction, vtkRenderer,
                                             vtkRenderWindow, vtkVolume, vtkVolumeProperty)
    from vtkmodules.vtkRenderingVolume import vtkFixedPointVolumeRayCastMapper

    vtkMultiThreader.SetGlobalMaximumNumberOfThreads(threads)
    nz, ny, nx = vol.shape
    img = vtkImageData()
    img.SetDimensions(nx, ny, nz)
    img.SetOrigin(0, 0, 0)
    img.SetSpacing(*spacing)
    arr = numpy_to_vtk(vol.reshape(-1), deep=True)  # X fastest, as in the raw file
    arr.SetName("scalars")
    img.GetPointData().SetScalars(arr)

    otf = vtkPiecewiseFunction()
    for v, a in tf["opacity"]:
        otf.AddPoint(v, a)
    ctf = vtkColorTransferFunction()
    ctf.SetColorSpaceToRGB()
    for v, r, g, b in tf["color"]:
        ctf.AddRGBPoint(v, r, g, b)
    prop = vtkVolumeProperty()
    prop.SetScalarOpacity(otf)
    prop.SetColor(ctf)
    prop.SetScalarOpacityUnitDistance(tf["unit_distance"])
    prop.SetInterpolationTypeToLinear()
    prop.ShadeOff()
    prop.IndependentComponentsOn()

    mapper = vtkFixedPointVolumeRayCastMapper()
    mapper.SetInputData(img)
    mapper.SetBlendModeToComposite()
    mapper.SetAutoAdjustSampleDistances(0)
    mapper.SetLockSampleDistanceToInputSpacing(0)
    mapper.SetSampleDistance(step_world)
    mapper.SetInteractiveSampleDistance(step_world)
    mapper.SetImageSampleDistance(1.0)
    mapper.SetMinimumImageSampleDistance(1.0)
    mapper.SetMaximumImageSampleDistance(1.0)
    mapper.SetIntermixIntersectingGeometry(0)
    mapper.SetCropping(0)
    mapper.SetNumberOfThreads(threads)

    volume = vtkVolume()
    volume.SetMapper(mapper)
    volume.SetProperty(prop)
    ren = vtkRenderer()
    ren.SetBackground(0, 0, 0)
    ren.AddVolume(volume)
    rw = vtkRenderWindow()
    rw.SetOffScreenRendering(1)
    rw.SetMultiSamples(0)
    rw.SetSize(*size)
    rw.AddRenderer(ren)
    return rw, ren, mapper


def vtk_set_camera(ren, cam):
    c = ren.GetActiveCamera()
    c.SetParallelProjection(0)
    c.SetPosition(*cam["eye"])
    c.SetFocalPoint(*cam["center"])
    c.SetViewUp(*cam["up"])
    c.SetViewAngle(cam["fov"])
    c.OrthogonalizeViewUp()
    ren.ResetCameraClippingRange()


def vtk_grab(rw):
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkRenderingCore import vtkWindowToImageFilter
    w2i = vtkWindowToImageFilter()
    w2i.SetInput(rw)
    w2i.SetInputBufferTypeToRGB()
    w2i.ReadFrontBufferOff()
    w2i.Update()
    im = w2i.GetOutput()
    w, h, _ = im.GetDimensions()
    a = vtk_to_numpy(im.GetPointData().GetScalars()).reshape(h, w, -1)[:, :, :3]
    return np.ascontiguousarray(a[::-1])  # VTK's first row is the bottom one


class VtkPeer:
    """The peer set up once (the volume upload stays out of the timings); `render_all` renders
    every camera once, timed, after a warm-up render per camera the first time."""

    def __init__(self, vol, spacing, tf, step_world, size, threads, cams, prefix):
        self.rw, self.ren, self.mapper = setup_vtk(vol, spacing, tf, step_world, size, threads)
        self.cams, self.prefix = cams, prefix
        self.times, self.draw, self.images = [], [], []
        self.cpu = self.wall = 0.0

    def render_all(self):
        warm = not self.images
        for i, cam in enumerate(self.cams):
            vtk_set_camera(self.ren, cam)
            if warm:
                self.rw.Render()  # warm-up: upload, min/max volume, tables
                self.images.append(vtk_grab(self.rw))
                write_png(OUT / f"{self.prefix}_vtk_{i + 1:03d}.png", self.images[-1])
            self.ren.GetActiveCamera().Modified()
            c0, t0 = time.process_time(), time.perf_counter()
            self.rw.Render()
            t1 = time.perf_counter()
            self.cpu += time.process_time() - c0
            self.wall += t1 - t0
            self.times.append((t1 - t0) * 1000)
            self.draw.append(self.mapper.GetTimeToDraw() * 1000)

    def info(self):
        return {"window": self.rw.GetClassName(), "threads": self.mapper.GetNumberOfThreads(),
                "cpu_per_wall": self.cpu / self.wall if self.wall else 0.0}

    def close(self):
        self.rw.Finalize()


# ---------------------------------------------------------------------------------------------
# Images

def write_png(path, rgb):
    from vtkmodules.util.numpy_support import numpy_to_vtk
    from vtkmodules.vtkCommonDataModel import vtkImageData
    from vtkmodules.vtkIOImage import vtkPNGWriter
    h, w, _ = rgb.shape
    im = vtkImageData()
    im.SetDimensions(w, h, 1)
    im.GetPointData().SetScalars(numpy_to_vtk(rgb[::-1].reshape(-1, 3).copy(), deep=True))
    wr = vtkPNGWriter()
    wr.SetFileName(str(path))
    wr.SetInputData(im)
    wr.Write()


def read_png(path):
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOImage import vtkPNGReader
    r = vtkPNGReader()
    r.SetFileName(str(path))
    r.Update()
    im = r.GetOutput()
    w, h, _ = im.GetDimensions()
    a = vtk_to_numpy(im.GetPointData().GetScalars()).reshape(h, w, -1)[:, :, :3]
    return np.ascontiguousarray(a[::-1])


def psnr(a, b):
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return math.inf if mse == 0 else 10 * math.log10(255.0 ** 2 / mse)


# ---------------------------------------------------------------------------------------------

def run_ours(input_args, tf_path, size, step, threads, ert, frames, repeat, prefix, partition):
    cmd = [str(RENDER), *input_args, "--suite", "axisorbit", "--frames", str(frames),
           *(["--partition", partition] if partition else []),
           "--size", f"{size[0]}x{size[1]}", "--step", str(step), "--threads", str(threads),
           "--ert", f"{ert:.4f}", "--tf", str(tf_path), "--repeat", str(repeat + 1), "--stats",
           "--out", str(OUT / f"{prefix}_ours_%03d.png")]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    stats = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    times, seen = [], set()
    for s in stats:
        if s["frame"] in seen:
            times.append(s["ms"])
        seen.add(s["frame"])  # the first render of each frame is the warm-up
    return cmd, times


def bench_dataset(name, args, tmp):
    size = tuple(int(x) for x in args.size.split("x"))
    if name.startswith("blobs:"):
        n = int(name.split(":")[1])
        dims, spacing = (n, n, n), (1.0, 1.0, 1.0)
        t0 = time.perf_counter()
        vol = blobs_volume(dims)
        raw = Path(tmp) / f"blobs{n}.raw"
        vol.tofile(raw)
        same, vcmds = verify_blobs(raw, n, tmp)
        print(f"  numpy blobs:{n} generated in {time.perf_counter() - t0:.1f} s; "
              f"identical renders of --synthetic and the numpy copy (alternating-colour TF, 2 views): "
              f"{'yes' if same else 'NO'}")
        for c in vcmds:
            print("    " + shlex.join(c))
        if not same:
            print("  WARNING: the numpy blobs volume differs from ours; VTK renders the numpy one")
        input_args = ["--synthetic", name]
        prefix = f"blobs{n}"
    else:
        meta_path = Path(name)
        meta = json.loads(meta_path.read_text())
        assert meta.get("dtype", "uint8") == "uint8", "this script handles 8-bit volumes"
        dims, spacing = tuple(meta["dims"]), tuple(float(s) for s in meta["spacing_mm"])
        vol = np.fromfile(meta_path.parent / meta["raw_file"], np.uint8).reshape(dims[::-1])
        input_args = ["--meta", str(meta_path)]
        prefix = meta["name"]
    step_world = args.step * min(spacing)
    value_max = 255  # our 8-bit lookup table spans 0..255 whatever the data's maximum
    if args.tf:
        tf = json.loads(Path(args.tf).read_text())
        if not tf.get("unit_distance", 0) > 0:
            tf["unit_distance"] = min(spacing)  # ours: one voxel when left out or <= 0
    else:
        tf = transfer_function(int(vol.max()) if args.tf_to_max else value_max, min(spacing))
    tf_path = OUT / f"{prefix}_tf.json"
    tf_path.write_text(json.dumps(tf))
    cams = axisorbit_cameras(dims, spacing, args.frames)

    # Interleaved rounds: each round runs our CLI over the frames (one warm-up render per frame,
    # then one timed), then the peer over the same frames (one timed render each), so a change in
    # the load of the shared machine during the run hits both sides alike.
    peer = VtkPeer(vol, spacing, tf, step_world, size, args.threads, cams, prefix)
    ours_ms, per_round = [], []
    for _ in range(args.rounds):
        cmd, t = run_ours(input_args, tf_path, size, args.step, args.threads, FP_ERT, args.frames,
                          1, prefix, args.partition)
        n0 = len(peer.times)
        peer.render_all()
        ours_ms += t
        per_round.append((statistics.median(t), statistics.median(peer.times[n0:])))
    vtk_ms, vtk_draw, vtk_imgs, info = peer.times, peer.draw, peer.images, peer.info()
    peer.close()
    psnrs = []
    for i, vimg in enumerate(vtk_imgs):
        ours = read_png(OUT / f"{prefix}_ours_{i + 1:03d}.png")
        psnrs.append(psnr(ours, vimg))
        diff = np.clip(np.abs(ours.astype(int) - vimg.astype(int)) * 4, 0, 255).astype(np.uint8)
        write_png(OUT / f"{prefix}_diff4x_{i + 1:03d}.png", diff)
    mo, mv = statistics.median(ours_ms), statistics.median(vtk_ms)
    print(f"  dims {dims[0]}x{dims[1]}x{dims[2]}, spacing {spacing}, step {step_world} world units, "
          f"{len(cams)} axisorbit frames at {size[0]}x{size[1]}, {args.threads} threads "
          f"(VTK mapper threads {info['threads']}, window {info['window']})")
    print(f"  ours: median {mo:.1f} ms/frame over {len(ours_ms)} renders "
          f"(min {min(ours_ms):.1f}, max {max(ours_ms):.1f})")
    print(f"    {shlex.join(cmd)}   (once per round)")
    print(f"  VTK vtkFixedPointVolumeRayCastMapper: median {mv:.1f} ms/frame (Render() wall) over "
          f"{len(vtk_ms)} renders (min {min(vtk_ms):.1f}, max {max(vtk_ms):.1f}); "
          f"mapper TimeToDraw median {statistics.median(vtk_draw):.1f} ms; "
          f"process CPU/wall during Render() {info['cpu_per_wall']:.2f}")
    print(f"  ratio VTK/ours: {mv / mo:.2f}   (per round, median ms ours/VTK: "
          + ", ".join(f"{a:.0f}/{b:.0f}" for a, b in per_round) + ")")
    print(f"  PSNR ours vs VTK per frame (dB): " + " ".join(f"{p:.1f}" for p in psnrs))
    print(f"  PSNR median {statistics.median(psnrs):.1f} dB, min {min(psnrs):.1f} dB")
    return {"dataset": name, "ours_ms": mo, "vtk_ms": mv, "ratio": mv / mo,
            "psnr_median": statistics.median(psnrs), "psnr_min": min(psnrs)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("datasets", nargs="*",
                    help=f"blobs:N or a meta.json (default: blobs:256 and {MRICRON})")
    ap.add_argument("--frames", type=int, default=12, help="axisorbit frames (12)")
    ap.add_argument("--rounds", type=int, default=5,
                    help="interleaved rounds; each times every frame once on each side (5)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--size", default="800x600")
    ap.add_argument("--partition", help="our partition (default: the CLI's, image-tiled)")
    ap.add_argument("--step", type=float, default=1.0, help="sample distance in voxels (1)")
    ap.add_argument("--tf", help="transfer function JSON (ours format) instead of the default")
    ap.add_argument("--tf-to-max", action="store_true",
                    help="spread the transfer function over the data's maximum, not 0..255")
    args = ap.parse_args()
    datasets = args.datasets or ["blobs:256", str(MRICRON)]
    if not RENDER.exists():
        sys.exit(f"{RENDER} is missing: run `make build` first")
    OUT.mkdir(parents=True, exist_ok=True)
    me = shlex.join([".venv/bin/python", "bench/vtk_peer.py", *sys.argv[1:]])
    print(f"vtk_peer: {me}")
    import vtkmodules
    print(f"VTK {vtkmodules.__version__}, early termination at opacity {FP_ERT:.4f} for both")
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for d in datasets:
            print(f"\n== {d}")
            results.append(bench_dataset(d, args, tmp))
    print("\nsummary (reproduce with: " + me + ")")
    print("| dataset | VTK ms | ours ms | VTK/ours | PSNR median (min) dB |")
    print("|---|---|---|---|---|")
    for r in results:
        print(f"| {Path(r['dataset']).parent.name or r['dataset']} | {r['vtk_ms']:.1f} | "
              f"{r['ours_ms']:.1f} | {r['ratio']:.2f} | {r['psnr_median']:.1f} "
              f"({r['psnr_min']:.1f}) |")
    print(f"images: {OUT}")


if __name__ == "__main__":
    main()
