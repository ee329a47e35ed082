"""The command-line renderer, run as a real process: outputs, statistics and every bad input."""

import json
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
RENDER = Path(os.environ.get("RENDASUNDER_BUILD", ROOT / "build")) / "bin" / "rendasunder-render"


# Under the sanitizer build a memory error exits with its own code, never mistaken for a clean error.
ENV = {**os.environ, "ASAN_OPTIONS": "exitcode=86", "UBSAN_OPTIONS": "halt_on_error=1:exitcode=87"}


def run(*args, timeout=300):
    return subprocess.run([str(RENDER), *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=ENV)


def fails_with(result, *fragments):
    """A clean failure: non-zero exit (not a signal), one error line naming the problem."""
    assert result.returncode in (1, 2), (result.returncode, result.stderr)
    errors = [line for line in result.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1, result.stderr
    for fragment in fragments:
        assert fragment in errors[0], errors[0]


@pytest.fixture
def raw_volume(tmp_path):
    path = tmp_path / "v.raw"
    path.write_bytes(bytes(range(256)) * 64)  # 16 KiB: 16x32x32 at 8 bits
    return path


@pytest.mark.parametrize("ext,magic", [(".png", b"\x89PNG"), (".ppm", b"P6"), (".jpg", b"\xff\xd8")])
def test_writes_each_format(tmp_path, ext, magic):
    out = tmp_path / f"frame{ext}"
    r = run("--synthetic", "blobs:32", "--size", "64x48", "--out", out)
    assert r.returncode == 0, r.stderr
    assert out.read_bytes().startswith(magic)


def test_stats_lines_for_a_suite(tmp_path):
    r = run("--synthetic", "blobs:32", "--size", "40x30", "--suite", "axisorbit", "--frames", "5",
            "--stats", "--out", tmp_path / "f%03d.png", "--partition", "bisection")
    assert r.returncode == 0, r.stderr
    lines = [json.loads(line) for line in r.stdout.splitlines()]
    assert [line["frame"] for line in lines] == [1, 2, 3, 4, 5]
    for line in lines:
        for key in ("ms", "rays", "samples", "ns_per_sample", "bricks_rendered", "bricks_skipped",
                    "load_balance"):
            assert key in line
        assert line["rays"] == 40 * 30
        assert 0 < line["load_balance"] <= 1
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"f{i:03d}.png" for i in range(1, 6)]
    # Without --partition, the fastest in one process (issue 18, item 8): the image partition.
    r = run("--synthetic", "blobs:32", "--size", "40x30", "--stats", "--out", tmp_path / "d.png")
    assert json.loads(r.stdout)["partition"] == "image-tiled", r.stdout


def test_whole_suites_have_their_frame_counts():
    for suite, frames in (("axisorbit", 132), ("typicalview", 150)):
        r = run("--synthetic", "blobs:16", "--size", "8x6", "--suite", suite, "--stats")
        assert r.returncode == 0, r.stderr
        assert len(r.stdout.splitlines()) == frames


def test_raw_with_spacing_and_camera(tmp_path, raw_volume):
    out = tmp_path / "raw.png"
    r = run("--raw", raw_volume, "--dims", 16, 32, 32, "--spacing", 2, 1, 1, "--eye", 15, 15, 100,
            "--center", 15, 15, 15, "--up", 0, 1, 0, "--fov", 40, "--size", "32x32", "--out", out)
    assert r.returncode == 0, r.stderr
    assert out.exists()


def test_auto_bricks_are_reported(tmp_path):
    r = run("--synthetic", "blobs:32", "--size", "16x16", "--out", tmp_path / "a.png")
    assert "auto chose edge" in r.stderr


def test_missing_file():
    fails_with(run("--raw", "/no/such.raw", "--dims", 4, 4, 4, "--out", "/tmp/x.png"),
               "/no/such.raw")


def test_missing_meta():
    fails_with(run("--meta", "/no/meta.json", "--out", "/tmp/x.png"), "/no/meta.json")


def test_truncated_file(raw_volume):
    fails_with(run("--raw", raw_volume, "--dims", 32, 32, 32, "--out", "/tmp/x.png"),
               "truncated", "32x32x32")


def test_dims_that_do_not_match(raw_volume):
    fails_with(run("--raw", raw_volume, "--dims", 8, 32, 32, "--out", "/tmp/x.png"),
               "wrong dims")


def test_truncated_meta_dataset(tmp_path):
    (tmp_path / "v.raw").write_bytes(b"\0" * 100)
    (tmp_path / "meta.json").write_text(json.dumps({"raw_file": "v.raw", "dims": [8, 8, 8],
                                                    "dtype": "uint8"}))
    fails_with(run("--meta", tmp_path / "meta.json", "--out", "/tmp/x.png"), "truncated")


@pytest.mark.parametrize("dims", [(0, 4, 4), (4, -1, 4), (1, 4, 4), (100000, 4, 4),
                                  (30000, 30000, 30000)])
def test_zero_or_absurd_dims(raw_volume, dims):
    fails_with(run("--raw", raw_volume, "--dims", *dims, "--out", "/tmp/x.png"), "dims")


@pytest.mark.parametrize("camera", [
    ("--eye", "nan", 0, 0, "--center", 0, 0, 0, "--up", 0, 1, 0),
    ("--orbit", 0, "nan", 2),
    ("--orbit", 0, 0, "inf"),
])
def test_nan_camera(camera):
    fails_with(run("--synthetic", "blobs:16", *camera, "--out", "/tmp/x.png"), "finite")


def test_degenerate_camera():
    fails_with(run("--synthetic", "blobs:16", "--eye", 1, 1, 1, "--center", 1, 1, 1, "--up", 0, 1,
                   0, "--out", "/tmp/x.png"), "coincide")


def test_unknown_preset():
    fails_with(run("--synthetic", "blobs:16", "--tf", "rainbow", "--out", "/tmp/x.png"),
               "rainbow")


def test_bad_transfer_function_file(tmp_path):
    tf = tmp_path / "tf.json"
    tf.write_text('{"opacity": [[0, 3]], "color": [[0, 1, 1, 1]]}')
    fails_with(run("--synthetic", "blobs:16", "--tf", tf, "--out", "/tmp/x.png"), "opacity")


def test_a_label_map_takes_the_labels_preset_and_refuses_bad_maps(tmp_path):
    # A label map (meta.json "kind": "labels") renders with the labels preset unless told
    # otherwise: only the palette's colours of ids 1 and 2 (opaque, unshaded), and black.
    import numpy as np
    from PIL import Image
    ids = np.zeros((16, 16, 16), np.uint8)  # z, y, x
    ids[4:12, 4:12, 4:8], ids[4:12, 4:12, 8:12] = 1, 2
    (tmp_path / "ids.raw").write_bytes(ids.tobytes())
    (tmp_path / "meta.json").write_text(json.dumps(
        {"raw_file": "ids.raw", "dims": [16, 16, 16], "dtype": "uint8", "spacing_mm": [1, 1, 1],
         "kind": "labels"}))
    out = tmp_path / "f.png"
    r = run("--meta", tmp_path / "meta.json", "--orbit", 20, 10, 2, "--size", "64x48", "--out", out)
    assert r.returncode == 0, r.stderr
    preset = json.loads(run("--print-presets", 8).stdout)["labels"]["labels"]
    palette = {tuple(round(255 * c) for c in preset[i][:3]) for i in ("1", "2")}
    colours = {tuple(p) for p in np.asarray(Image.open(out).convert("RGB")).reshape(-1, 3)}
    assert colours - {(0, 0, 0)} == palette
    tf = tmp_path / "tf.json"
    tf.write_text('{"labels": {"1": [1, 0, 0, 1], "70000": [0, 1, 0, 1]}}')
    fails_with(run("--meta", tmp_path / "meta.json", "--tf", tf, "--out", out), "label ids")


@pytest.mark.parametrize("args,fragment", [
    (("--size", "0x10"), "image size"),
    (("--size", "100000x100000"), "image size"),
    (("--size", "big"), "WxH"),
    (("--step", "0"), "step"),
    (("--ert", "2"), "early termination"),
    (("--partition", "random"), "random"),
    (("--bricks", "-3"), "--bricks"),
    (("--resolution-level", "9"), "resolution level"),
    (("--mode", "xray"), "xray"),
    (("--frobnicate",), "--frobnicate"),
])
def test_bad_options(args, fragment):
    fails_with(run("--synthetic", "blobs:16", *args, "--out", "/tmp/x.png"), fragment)


def test_unknown_synthetic_kind():
    fails_with(run("--synthetic", "teapot:16", "--out", "/tmp/x.png"), "teapot")


def test_unknown_suite():
    fails_with(run("--synthetic", "blobs:16", "--suite", "barrelroll"), "barrelroll")


def test_unwritable_output():
    fails_with(run("--synthetic", "blobs:16", "--size", "8x8", "--out", "/no/dir/x.png"),
               "/no/dir/x.png")


def test_print_defaults_gives_the_limits_others_share():
    doc = json.loads(subprocess.run([str(RENDER), "--print-defaults"],
                                    capture_output=True, text=True, check=True).stdout)
    assert doc["limits"]["step"] == [0.01, 100] and doc["limits"]["image_side"] == 16384
    assert doc["defaults"]["orbit"] == {"azimuth": 30, "elevation": 20, "distance": 3}
    assert doc["ray_share"][0] == 1 and doc["ray_share"] == sorted(doc["ray_share"], reverse=True)
