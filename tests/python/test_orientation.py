"""Anatomical orientation, from the source file to the first view: the ingester's
`orientation.axes` for NIfTI, DICOM and NRRD (server/ingest/FORMAT.md), the gateway's default
camera and REST orbit for a dataset that has one (the anterior view, superior up, orbiting about
superior), while a dataset without one keeps its own axes, and the CLI's --orientation, which
renders the gateway's orbit cameras."""
from __future__ import annotations

import json
import math

import nibabel as nib
import nrrd
import numpy as np
import pytest

from gateway_inprocess import gateway, write_datasets
from test_cluster import max_difference
from test_ingest import converted, write_dicom_series
from test_render_cli import fails_with, run as render

from gateway.datasets import read_dataset  # noqa: E402  (server/ is on the path: gateway_inprocess)

# Voxel axes of a head scanned in an odd order: +x to the patient's left, +y inferior, +z
# posterior (RAS columns of the affine), with anisotropic spacing.
ODD_AFFINE = np.array([[-0.9, 0, 0, 80], [0, 0, -1.1, 100], [0, -1.3, 0, 60], [0, 0, 0, 1.0]])


def nifti(path, affine, shape=(20, 24, 18), codes=True):
    v = np.random.default_rng(1).integers(0, 200, shape, dtype=np.uint8)
    img = nib.Nifti1Image(v, affine if codes else None)  # no affine: qform and sform code 0
    nib.save(img, path)
    assert codes == bool(nib.load(path).header["sform_code"])
    return path


def test_nifti_records_the_axes_of_its_affine(tmp_path):
    meta = converted(nifti(tmp_path / "h.nii.gz", ODD_AFFINE), "--out", tmp_path / "h")
    assert meta["orientation"]["frame"] == "RAS" and meta["orientation"]["axes"] == "LIP"
    assert "".join(nib.aff2axcodes(ODD_AFFINE)) == "LIP"  # the same reading as nibabel's
    # an oblique affine: each axis gets its nearest direction
    theta = math.radians(25)
    oblique = np.eye(4)
    oblique[:3, :3] = [[math.cos(theta), -math.sin(theta), 0], [math.sin(theta), math.cos(theta), 0],
                       [0, 0, -1]]
    meta = converted(nifti(tmp_path / "o.nii", oblique), "--out", tmp_path / "o")
    assert meta["orientation"]["axes"] == "RAI"


def test_nifti_without_qform_or_sform_has_no_orientation(tmp_path):
    meta = converted(nifti(tmp_path / "n.nii", None, codes=False), "--out", tmp_path / "n")
    assert meta["orientation"]["frame"] == "unknown" and meta["orientation"]["axes"] is None


@pytest.mark.parametrize("orientation, axes", [((1, 0, 0, 0, 1, 0), "LPS"),   # axial
                                               ((1, 0, 0, 0, 0, -1), "LIP"),  # coronal
                                               ((0, 1, 0, 0, 0, -1), "PIR")])  # sagittal
def test_dicom_series_records_lps_axes(tmp_path, orientation, axes):
    stored = np.random.default_rng(2).integers(-100, 900, (4, 10, 12), dtype=np.int16)
    write_dicom_series(tmp_path / "s", stored, orientation=orientation)
    meta = converted(tmp_path / "s", "--out", tmp_path / "d")
    assert meta["orientation"]["frame"] == "LPS" and meta["orientation"]["axes"] == axes


@pytest.mark.parametrize("space, axes", [("left-posterior-superior", "LIP"),
                                         ("right-anterior-superior", "RIA"),
                                         (None, None)])
def test_nrrd_records_the_axes_of_its_space(tmp_path, space, axes):
    v = np.zeros((12, 10, 8), np.uint8)  # x, y, z
    v[2:6, 3:7, 1:4] = 200
    dirs = np.array([[0.8, 0, 0], [0, 0, -0.9], [0, 2.5, 0]])  # one row per axis x, y, z
    header = {"space directions": dirs, "kinds": ["domain"] * 3, "encoding": "raw"}
    header.update({"space": space} if space else {"space dimension": 3})
    nrrd.write(str(tmp_path / "v.nrrd"), v, header)
    meta = converted(tmp_path / "v.nrrd", "--out", tmp_path / "n")
    assert meta["orientation"]["axes"] == axes


def toward(affine: np.ndarray, world_axis: int) -> np.ndarray:
    """The volume-frame unit vector nearest the RAS world axis (0 R, 1 A, 2 S): the voxel axis
    whose affine column leans most that way, signed."""
    row = affine[world_axis, :3]
    v = np.zeros(3)
    v[np.argmax(np.abs(row))] = np.sign(row[np.argmax(np.abs(row))])
    return v


@pytest.fixture
def oriented(tmp_path):
    """(TestClient, FakeCluster) over the usual test datasets and the odd head, ingested."""
    write_datasets(tmp_path / "data")
    converted(nifti(tmp_path / "h.nii.gz", ODD_AFFINE), "--out", tmp_path / "data" / "head")
    with gateway(tmp_path) as pair:
        yield pair


def forward_and_up(c: dict) -> tuple[np.ndarray, np.ndarray]:
    forward = np.subtract(c["center"], c["eye"])
    return forward / np.linalg.norm(forward), np.asarray(c["up"]) / np.linalg.norm(c["up"])


def test_the_first_view_of_an_oriented_head_is_its_face_superior_up(oriented):
    client, _ = oriented
    d = client.get("/api/v1/datasets/head").json()
    assert d["orientation"] == "LIP"
    forward, up = forward_and_up(d["default_camera"])
    anterior, superior = toward(ODD_AFFINE, 1), toward(ODD_AFFINE, 2)
    np.testing.assert_allclose(forward, -anterior, atol=1e-9)  # looking at the face
    np.testing.assert_allclose(up, superior, atol=1e-9)
    np.testing.assert_allclose(d["default_camera"]["center"], (np.array(d["box"]["hi"])) / 2)
    # the others keep their own axes
    listed = {x["id"]: x for x in client.get("/api/v1/datasets").json()["datasets"]}
    assert listed["blob"]["orientation"] is None and listed["blob"]["default_camera"]["up"] == [0, 1, 0]
    assert listed["ct"]["default_camera"]["up"] == [0, 0, 1]


def test_the_rest_orbit_turns_about_superior(oriented):
    client, cluster = oriented
    anterior, superior = toward(ODD_AFFINE, 1), toward(ODD_AFFINE, 2)
    left = -toward(ODD_AFFINE, 0)
    for (az, el), eye_side, want_up in [((0, 0), anterior, superior), ((90, 0), left, superior),
                                        ((180, 0), -anterior, superior),
                                        ((0, 90), superior, -anterior)]:
        r = client.get(f"/api/v1/datasets/head/snapshot?azimuth={az}&elevation={el}&width=32&height=24")
        assert r.status_code == 200, r.text
        c = cluster.requests[-1]["camera"]
        eye, center = np.array([c.eye.x, c.eye.y, c.eye.z]), np.array([c.center.x, c.center.y, c.center.z])
        np.testing.assert_allclose((eye - center) / np.linalg.norm(eye - center), eye_side, atol=1e-6)
        np.testing.assert_allclose([c.up.x, c.up.y, c.up.z], want_up, atol=1e-6)
    # a dataset without an orientation orbits about +Y, as the core does
    client.get("/api/v1/datasets/blob/snapshot?azimuth=0&elevation=0&width=32&height=24")
    c = cluster.requests[-1]["camera"]
    assert c.eye.z > c.center.z and [c.up.x, c.up.y, c.up.z] == pytest.approx([0, 1, 0])


def test_a_dicom_head_opens_at_its_face_too(tmp_path):
    """A coronal series (LPS rows +x, columns -z): the first view from its direction cosines."""
    write_datasets(tmp_path / "data")
    stored = np.random.default_rng(3).integers(0, 900, (6, 10, 12), dtype=np.int16)
    write_dicom_series(tmp_path / "s", stored, orientation=(1, 0, 0, 0, 0, -1))
    meta = converted(tmp_path / "s", "--out", tmp_path / "data" / "cor")
    direction = np.array(meta["orientation"]["direction"])  # columns: LPS world steps of +x +y +z

    def nearest(world_lps):
        d = direction.T @ world_lps
        v = np.zeros(3)
        v[np.argmax(np.abs(d))] = np.sign(d[np.argmax(np.abs(d))])
        return v

    with gateway(tmp_path) as (client, _):
        d = client.get("/api/v1/datasets/cor").json()
    forward, up = forward_and_up(d["default_camera"])
    np.testing.assert_allclose(forward, -nearest([0, -1, 0]), atol=1e-9)  # anterior is -P
    np.testing.assert_allclose(up, nearest([0, 0, 1]), atol=1e-9)


@pytest.mark.parametrize("axes", ["RAX", "RRS", "ras", 3, ["R", "A", "S"]])
def test_a_bad_orientation_code_is_named(tmp_path, axes):
    write_datasets(tmp_path / "data")
    meta_path = tmp_path / "data" / "blob" / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta_path.write_text(json.dumps({**meta, "orientation": {"axes": axes}}))
    with gateway(tmp_path) as (client, _):
        r = client.get("/api/v1/datasets/blob")
        assert r.status_code == 404
        assert "'orientation.axes' must be 3 letters" in r.json()["error"]["message"]


def test_a_plain_raw_dataset_may_state_its_axes_and_prose_is_ignored(tmp_path):
    write_datasets(tmp_path / "data")
    for name, orientation in (("blob", {"axes": "RAS"}), ("ct", "RAS+, reoriented by nibabel")):
        meta_path = tmp_path / "data" / name / "meta.json"
        meta_path.write_text(json.dumps({**json.loads(meta_path.read_text()), "orientation": orientation}))
    with gateway(tmp_path) as (client, _):
        blob, ct = (client.get(f"/api/v1/datasets/{n}").json() for n in ("blob", "ct"))
        assert blob["orientation"] == "RAS" and ct["orientation"] is None
        forward, up = forward_and_up(blob["default_camera"])
        np.testing.assert_allclose(forward, [0, -1, 0], atol=1e-9)
        np.testing.assert_allclose(up, [0, 0, 1], atol=1e-9)


# -- the CLI's --orientation: the core's orbit about superior ------------------------------------

@pytest.fixture
def head_store(tmp_path):
    converted(nifti(tmp_path / "h.nii.gz", ODD_AFFINE), "--out", tmp_path / "head")
    return tmp_path / "head" / "meta.json"


def camera_args(c) -> list:
    return ["--eye", *c.eye, "--center", *c.center, "--up", *c.up]


@pytest.mark.parametrize("orbit", [None, (0, 0, 3), (90, 0, 2.5), (30, 20, 3), (0, 90, 3)])
def test_the_cli_orbits_an_oriented_volume_as_the_gateway_does(tmp_path, head_store, orbit):
    """--orientation with --orbit (or alone: the anterior view) renders the gateway's
    Dataset.orbit camera, given to the CLI as --eye/--center/--up."""
    ds = read_dataset(head_store.parent)
    want = ds.orbit(*(orbit or (0, 0, 3)))
    common = ["--meta", head_store, "--size", "64x48", "--tf", "grayscale"]
    r = render(*common, "--orientation", "LIP", *(["--orbit", *orbit] if orbit else []),
               "--out", tmp_path / "a.ppm")
    assert r.returncode == 0, r.stderr
    r = render(*common, *camera_args(want), "--out", tmp_path / "b.ppm")
    assert r.returncode == 0, r.stderr
    assert max_difference(tmp_path / "a.ppm", tmp_path / "b.ppm") <= 2
    # without --orientation the core's orbit about +Y: another picture
    r = render(*common, *(["--orbit", *orbit] if orbit else ["--orbit", 0, 0, 3]), "--out", tmp_path / "c.ppm")
    assert r.returncode == 0, r.stderr
    assert max_difference(tmp_path / "a.ppm", tmp_path / "c.ppm") > 20


@pytest.mark.parametrize("code", ["RAX", "RRS", "ras", "RA", "RASR", ""])
def test_the_cli_names_a_bad_orientation(head_store, tmp_path, code):
    r = render("--meta", head_store, "--size", "16x12", "--orientation", code, "--out", tmp_path / "x.ppm")
    fails_with(r, "--orientation must be 3 letters")
    assert r.returncode == 2


def test_the_cli_takes_orientation_with_an_orbit_not_with_an_eye(head_store, tmp_path):
    r = render("--meta", head_store, "--size", "16x12", "--orientation", "RAS", "--eye", 0, 0, 100,
               "--center", 0, 0, 0, "--up", 0, 1, 0, "--out", tmp_path / "x.ppm")
    fails_with(r, "--orientation goes with --orbit")
