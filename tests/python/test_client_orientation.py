"""Anatomical orientation in Chromium against the real gateway and cluster (issue 19, item 5): a
head ingested from NIfTI opens upright and facing the user, whatever its voxel order; a drag
orbits it about its superior axis; the standard-view buttons and the gizmo's letters follow its
orientation, and a dataset without one gets the volume's own axes. The head is a synthetic one
stored in an odd voxel order, and the real MNI template when ../shared/data has it. Screenshots
go to build/test-output/client/orientation_*.png."""
from __future__ import annotations

import base64
import json
import time
from pathlib import Path

import nibabel as nib
import numpy as np
import pytest

from test_client import SHOTS, Page, browser, client_stack, difference, playwright  # noqa: F401 (browser: a fixture)
from test_ingest import converted
from test_orientation import ODD_AFFINE, toward

MNI = Path("/work/shared/data/nilearn_mni152_2009a_t1")
VIEWS = ("anterior", "posterior", "left", "right", "superior", "inferior")


def synthetic_head(path: Path) -> Path:
    """A head in RAS world space, stored in ODD_AFFINE's voxel order ("LIP"): an ellipsoid of 90,
    a bright crown (250) on its superior quarter and a bright nose (250) in front."""
    dims = (48, 40, 44)
    ijk = np.stack(np.meshgrid(*(np.arange(d) for d in dims), indexing="ij"), axis=-1)
    world = ijk @ ODD_AFFINE[:3, :3].T + ODD_AFFINE[:3, 3]
    centre = (ODD_AFFINE[:3, :3] @ ((np.array(dims) - 1) / 2)) + ODD_AFFINE[:3, 3]
    r = world - centre  # R, A, S from the centre, mm
    radii = np.array([17.0, 19.0, 20.0])
    inside = ((r / radii) ** 2).sum(-1) <= 1
    v = np.where(inside, 90, 0).astype(np.uint8)
    v[inside & (r[..., 2] > 10)] = 250
    nose = np.linalg.norm(r - [0, 19, 0], axis=-1) < 5
    v[nose] = 250
    nib.save(nib.Nifti1Image(v, ODD_AFFINE), path)
    return path


def mni_head(path: Path) -> Path:
    """The MNI template of ../shared/data back as the NIfTI it came from (RAS, 1 mm)."""
    meta = json.loads((MNI / "meta.json").read_text())
    x, y, z = meta["dims"]
    v = np.fromfile(MNI / meta["raw_file"], np.uint8).reshape(z, y, x).transpose(2, 1, 0)
    nib.save(nib.Nifti1Image(v, np.diag([1.0, 1.0, 1.0, 1.0])), path)
    return path


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    work = tmp_path_factory.mktemp("orientation")
    data = work / "data"
    data.mkdir()
    converted(synthetic_head(work / "head.nii.gz"), "--out", data / "head")
    if MNI.exists():
        converted(mni_head(work / "mni.nii"), "--out", data / "mni")
    yield from client_stack(work)


def open_dataset(ctx, gw, dataset: str) -> Page:
    p = Page(ctx, gw)
    p.page.goto(f"{gw.url}/?dataset={dataset}")
    p.wait_frames(1)
    p.page.uncheck("#box")  # the picture alone, for the brightness figures
    p.settle()
    return p


def click_and_settle(p: Page, selector: str) -> None:
    """A click that sends a camera, then until the refined frame of that camera is on screen (not
    the last one of the camera before)."""
    shown = p.frames()
    p.page.click(selector)
    p.wait_frames(shown + 1)
    p.settle()


def unit(v) -> np.ndarray:
    return np.asarray(v, float) / np.linalg.norm(v)


def looking(cam: dict) -> tuple[np.ndarray, np.ndarray]:
    """The camera's view direction and its up, made orthogonal to it, as the core does."""
    forward = unit(np.subtract(cam["center"], cam["eye"]))
    right = unit(np.cross(forward, cam["up"]))
    return forward, np.cross(right, forward)


def centroid(thumb: list[float], bright=150.0) -> tuple[float, float]:
    """Where the bright parts (crown, nose) are in the 64x40 picture, as fractions of its width
    and height from the top left; the gizmo's corner is left out."""
    a = np.array(thumb).reshape(40, 64)
    a[26:, 50:] = 0
    ys, xs = np.nonzero(a > bright)
    assert len(xs) > 10, "nothing bright in the picture"
    return xs.mean() / 64, ys.mean() / 40


def test_a_head_in_an_odd_voxel_order_opens_upright_facing_the_user(stack, browser):
    _, gw = stack
    p = open_dataset(browser, gw, "head")
    p.shot("orientation_01_head_first_frame")
    anterior, superior = toward(ODD_AFFINE, 1), toward(ODD_AFFINE, 2)
    forward, up = looking(p.camera())
    np.testing.assert_allclose(forward, -anterior, atol=1e-4)  # looking at the face
    np.testing.assert_allclose(up, superior, atol=1e-4)
    x, y = centroid(p.thumbnail())
    assert y < 0.45 and abs(x - 0.5) < 0.1, f"the crown is not on top ({x:.2f}, {y:.2f})"
    first = p.thumbnail()

    # The buttons and the gizmo speak anatomy.
    assert [p.page.inner_text(f"#view-{v}") for v in VIEWS] == ["A", "P", "L", "R", "S", "I"]
    assert p.page.get_attribute("#viewport", "data-axes") == "L R I S P A"  # +x -x +y -y +z -z
    p.page.click("#panel-toggle")  # the gizmo's corner, uncovered
    p.settle()
    p.shot("orientation_01b_head_gizmo")
    p.page.click("#panel-toggle")

    # A sideways drag orbits about superior: up stays superior, the height of the eye stays.
    eye0 = np.array(p.camera()["eye"])
    p.page.mouse.move(400, 320)
    p.page.mouse.down()
    for i in range(15):
        p.page.mouse.move(400 + 10 * i, 320)
        time.sleep(0.02)
    p.page.mouse.up()
    p.settle()
    p.shot("orientation_02_head_turned")
    cam = p.camera()
    np.testing.assert_allclose(unit(cam["up"]), superior, atol=1e-4)
    assert np.dot(cam["eye"], superior) == pytest.approx(np.dot(eye0, superior), abs=1e-3)
    assert np.linalg.norm(np.array(cam["eye"]) - eye0) > 1, "the drag did not turn the head"

    # From the left, the nose is on the left of the picture (anterior is to screen left).
    click_and_settle(p, "#view-left")
    p.shot("orientation_03_head_left")
    forward, up = looking(p.camera())
    np.testing.assert_allclose(forward, toward(ODD_AFFINE, 0), atol=1e-4)  # towards the right
    np.testing.assert_allclose(up, superior, atol=1e-4)
    x, y = centroid(p.thumbnail())
    assert x < 0.5 and y < 0.5, f"from the left, the nose and crown are at ({x:.2f}, {y:.2f})"

    # From above, anterior is up, as in Slicer.
    click_and_settle(p, "#view-superior")
    p.shot("orientation_04_head_superior")
    forward, up = looking(p.camera())
    np.testing.assert_allclose(forward, -superior, atol=1e-4)
    np.testing.assert_allclose(up, anterior, atol=1e-4)

    # The anterior button brings the face back: the first frame again.
    click_and_settle(p, "#view-anterior")
    p.shot("orientation_05_head_anterior_button")
    forward, up = looking(p.camera())
    np.testing.assert_allclose(forward, -anterior, atol=1e-4)
    np.testing.assert_allclose(up, superior, atol=1e-4)
    assert difference(first, p.thumbnail()) < 2, "the anterior button does not show the first view"
    assert not p.errors, p.errors


@pytest.mark.skipif(not MNI.exists(), reason="needs the MNI template in /work/shared/data")
def test_the_mni_head_opens_upright_and_matches_the_rest_anterior_view(stack, browser):
    _, gw = stack
    p = open_dataset(browser, gw, "mni")  # stored RAS, as the hidden MNI head
    p.shot("orientation_06_mni_first_frame")
    forward, up = looking(p.camera())
    np.testing.assert_allclose(forward, [0, -1, 0], atol=1e-4)  # RAS: looking along -A
    np.testing.assert_allclose(up, [0, 0, 1], atol=1e-4)
    # The REST snapshot at azimuth 0, elevation 0 is the same anterior view.
    size = p.page.evaluate("[document.querySelector('#viewport canvas').width,"
                           " document.querySelector('#viewport canvas').height]")
    shot = p.page.request.get(f"{gw.url}/api/v1/datasets/mni/snapshot?azimuth=0&elevation=0"
                              f"&width={size[0]}&height={size[1]}&format=png")
    assert shot.ok, shot.text()
    (SHOTS / "orientation_07_mni_rest_anterior.png").write_bytes(shot.body())
    rest = p.page.evaluate("""async (url) => {  // the same small grey picture as THUMBNAIL's
      const img = new Image(); img.src = url; await img.decode();
      const c = document.createElement('canvas'); c.width = 64; c.height = 40;
      const g = c.getContext('2d'); g.drawImage(img, 0, 0, 64, 40);
      const d = g.getImageData(0, 0, 64, 40).data, out = [];
      for (let i = 0; i < d.length; i += 4) out.push((d[i] + d[i + 1] + d[i + 2]) / 3);
      return out; }""", "data:image/png;base64," + base64.b64encode(shot.body()).decode())
    first = p.thumbnail()
    a, b = np.array(first).reshape(40, 64), np.array(rest).reshape(40, 64)
    a[26:, 50:] = b[26:, 50:] = 0  # not the gizmo
    # The same picture, not the crown from above (which differs by tens of grey levels).
    gap = np.abs(a - b).mean()
    assert gap < 6, f"the first frame is not the REST anterior view ({gap:.1f} grey levels apart)"
    click_and_settle(p, "#view-posterior")
    p.shot("orientation_08_mni_posterior")
    assert difference(first, p.thumbnail()) > 1
    click_and_settle(p, "#view-anterior")
    p.shot("orientation_09_mni_anterior_button")
    assert difference(first, p.thumbnail()) < 2
    assert not p.errors, p.errors


def test_a_dataset_without_orientation_keeps_its_own_axes(stack, browser):
    _, gw = stack
    p = open_dataset(browser, gw, "ct")
    assert p.camera()["up"] == pytest.approx([0, 0, 1])  # the CT's first view, as before
    assert [p.page.inner_text(f"#view-{v}") for v in VIEWS] == ["+Z", "−Z", "+X", "−X", "+Y", "−Y"]
    assert p.page.get_attribute("#viewport", "data-axes") == "+X −X +Y −Y +Z −Z"
    click_and_settle(p, "#view-anterior")  # from +Z, +Y up
    p.shot("orientation_10_ct_from_plus_z")
    forward, up = looking(p.camera())
    np.testing.assert_allclose(forward, [0, 0, -1], atol=1e-4)
    np.testing.assert_allclose(up, [0, 1, 0], atol=1e-4)
    assert not p.errors, p.errors
