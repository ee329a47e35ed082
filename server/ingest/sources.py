"""The readers: each input becomes one Volume, which knows its size, spacing and orientation and
hands out Z-slabs on demand, so no reader ever holds the whole volume (except compressed NRRD,
which pynrrd can only decode whole).

Arrays are indexed [z, y, x] (X fastest, as on disk); dims, spacing and orientation are (x, y, z).
The parsing is the libraries': numpy's memmap for raw, pynrrd, nibabel and pydicom. Where an
input may lead (a detached NRRD data file, the files of a DICOM folder) is paths.py's rule.
"""
from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .paths import data_file_problem, inside


class InputError(Exception):
    """Bad input: the message names the file and the problem (exit status 2)."""


RAW_DTYPES = ("uint8", "int8", "uint16", "int16", "uint32", "int32", "float32", "float64")
MAX_DIM = 1 << 15       # the core's limits (server/core/volume.cpp): a store it cannot load is
MAX_VOXELS = 1 << 36    # refused before it is written


@dataclass
class RawOptions:
    dims: tuple[int, int, int] | None = None
    dtype: str | None = None
    endian: str = "little"
    spacing: tuple[float, float, float] = (1.0, 1.0, 1.0)
    header_bytes: int = 0


@dataclass
class Volume:
    format: str                                   # nifti | nrrd | dicom | raw
    files: list[str]
    dims: tuple[int, int, int]
    source_dtype: str                             # the stored type, before any scaling
    spacing: tuple[float, float, float]
    read: Callable[[int, int], np.ndarray]        # slices [z0, z1) -> array [z, y, x]
    frame: str = "unknown"                        # RAS | LPS | unknown
    direction: list[list[float]] = field(default_factory=lambda: np.eye(3).tolist())  # rows; columns +x +y +z
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    modality: str = ""
    window: tuple[float, float] | None = None     # DICOM WindowCenter/Width as (lo, hi)
    scaling: dict = field(default_factory=dict)   # slope/intercept applied by the reader, for meta.json

    @property
    def name(self) -> str:
        return self.files[0] if len(self.files) == 1 else f"{Path(self.files[0]).parent}/"

    @property
    def axes(self) -> str | None:
        """The anatomical direction each voxel axis +x, +y, +z points to, as three letters of
        R/L, A/P, S/I ("LPS": +x to the patient's left...); None when the frame is unknown."""
        return axes_code(self.frame, self.direction)


def axes_code(frame: str, direction) -> str | None:
    """nibabel's aff2axcodes of the direction columns in RAS (an LPS frame's x and y negated);
    the nearest anatomical axis where the columns are oblique."""
    import nibabel as nib

    if frame not in ("RAS", "LPS"):
        return None
    affine = np.eye(4)
    affine[:3, :3] = np.asarray(direction, float)
    if frame == "LPS":
        affine[:2] *= -1
    if not np.isfinite(affine).all() or abs(np.linalg.det(affine[:3, :3])) < 1e-6:
        return None
    codes = nib.aff2axcodes(affine)
    return None if None in codes else "".join(codes)


def _check_dtype(dt: np.dtype, where: str) -> np.dtype:
    if dt.fields is not None or dt.shape:
        raise InputError(f"{where}: RGB or vector voxels ({dt}) are not supported, only scalar volumes")
    if dt.kind == "c":
        raise InputError(f"{where}: complex voxels ({dt}) are not supported")
    if dt.kind not in "biuf":
        raise InputError(f"{where}: voxel type {dt} is not supported")
    return dt


def _check_dims(dims, where: str) -> tuple[int, int, int]:
    dims = tuple(int(d) for d in dims)
    if len(dims) != 3:
        raise InputError(f"{where}: {len(dims)} dimensions, a volume needs 3")
    if min(dims) < 2:
        raise InputError(f"{where}: dims {dims[0]}x{dims[1]}x{dims[2]}: every axis needs at least 2 voxels")
    if max(dims) > MAX_DIM or math.prod(dims) > MAX_VOXELS:
        raise InputError(f"{where}: dims {dims[0]}x{dims[1]}x{dims[2]}: at most {MAX_DIM} voxels an "
                         "axis and 2^36 in all")
    return dims


def _check_spacing(spacing, where: str) -> tuple[float, float, float]:
    spacing = tuple(float(s) for s in spacing)
    if len(spacing) != 3 or not all(math.isfinite(s) and s > 0 for s in spacing):
        raise InputError(f"{where}: spacing {spacing} must be 3 positive numbers")
    return spacing


def _frame(direction_and_spacing: np.ndarray) -> tuple[tuple[float, ...], list[list[float]]]:
    """Spacing (column norms) and unit direction columns of a 3x3 matrix whose columns are the
    world steps of +x, +y, +z."""
    m = np.asarray(direction_and_spacing, float)
    norms = np.linalg.norm(m, axis=0)
    norms[norms == 0] = 1
    return tuple(norms.tolist()), (m / norms).tolist()


def _file_slices(path: Path, dt: np.dtype, dims: tuple[int, int, int], offset: int):
    """Slices [z0, z1) of an uncompressed volume at a byte offset, read (not mapped: the
    process's memory stays a slab, whatever the size of the file)."""
    per_slice = dims[0] * dims[1]

    def read(z0: int, z1: int) -> np.ndarray:
        # readinto, not np.fromfile: a Ctrl-C during np.fromfile's read came out as a TypeError
        # (numpy retrying the file as a path), not as the KeyboardInterrupt that ends a run cleanly.
        a = np.empty((z1 - z0) * per_slice, dt)
        with open(path, "rb") as f:
            f.seek(offset + z0 * per_slice * dt.itemsize)
            got = f.readinto(a.view(np.uint8))
        if got != a.nbytes:
            raise InputError(f"{path}: shorter than its header says (slices {z0}..{z1 - 1})")
        return a.reshape(z1 - z0, dims[1], dims[0])

    return read


# -- raw ------------------------------------------------------------------------------------------

def open_raw(path: Path, o: RawOptions) -> Volume:
    where = str(path)
    if o.dims is None or o.dtype is None:
        raise InputError(f"{where}: a raw file needs --dims X Y Z and --dtype")
    dims = _check_dims(o.dims, where)
    dt = np.dtype(o.dtype).newbyteorder("<" if o.endian == "little" else ">")
    expected = o.header_bytes + dims[0] * dims[1] * dims[2] * dt.itemsize
    size = path.stat().st_size
    if size != expected:
        raise InputError(f"{where}: {size} bytes, but dims {dims[0]}x{dims[1]}x{dims[2]} of {o.dtype}"
                         f" + {o.header_bytes} header bytes make {expected}")
    return Volume("raw", [where], dims, o.dtype, _check_spacing(o.spacing, where),
                  _file_slices(path, dt, dims, o.header_bytes))


# -- NRRD -----------------------------------------------------------------------------------------

_NRRD_FRAMES = {"left-posterior-superior": "LPS", "lps": "LPS",
                "right-anterior-superior": "RAS", "ras": "RAS"}


def open_nrrd(path: Path) -> Volume:
    import nrrd

    where = str(path)
    try:
        with open(path, "rb") as fh:
            header = nrrd.read_header(fh)
            offset = fh.tell()
        dt = nrrd.reader._determine_datatype(header)
    except (nrrd.NRRDError, ValueError, KeyError, UnicodeDecodeError) as e:
        raise InputError(f"{where}: not a readable NRRD file ({e})")
    kinds = [str(k).lower() for k in header.get("kinds", [])]
    if any(k in ("rgb-color", "rgba-color", "vector", "3-vector", "complex", "list", "3-color")
           for k in kinds):
        raise InputError(f"{where}: RGB or vector voxels ({', '.join(kinds)}) are not supported")
    _check_dtype(np.dtype(dt), where)
    dims = _check_dims(header["sizes"], where)

    spacing, direction, frame = (1.0, 1.0, 1.0), np.eye(3).tolist(), "unknown"
    origin = (0.0, 0.0, 0.0)
    if header.get("space directions") is not None:
        dirs = np.asarray(header["space directions"], float)
        if dirs.shape != (3, 3) or not np.isfinite(dirs).all():
            raise InputError(f"{where}: 'space directions' is not three 3-vectors")
        spacing, direction = _frame(dirs.T)  # pynrrd gives one row per axis
        frame = _NRRD_FRAMES.get(str(header.get("space", "")).lower(), "unknown")
        if header.get("space origin") is not None:
            origin = tuple(float(v) for v in header["space origin"])
    elif header.get("spacings") is not None:
        spacing = tuple(float(s) for s in header["spacings"])
    spacing = _check_spacing(spacing, where)

    encoding = str(header.get("encoding", "raw")).lower()
    line_skip = header.get("lineskip", header.get("line skip", 0))
    byte_skip = header.get("byteskip", header.get("byte skip", 0))
    data_file = header.get("datafile", header.get("data file"))
    problem = data_file_problem(path, str(data_file)) if data_file is not None else None
    if problem:
        raise InputError(problem)
    if encoding == "raw" and line_skip == 0 and byte_skip >= 0:
        target = path if data_file is None else path.parent / data_file
        start = offset + byte_skip if data_file is None else byte_skip
        need = dims[0] * dims[1] * dims[2] * np.dtype(dt).itemsize
        if not target.is_file() or target.stat().st_size < start + need:
            raise InputError(f"{target}: NRRD data is missing or shorter than {need} bytes")
        read = _file_slices(target, np.dtype(dt), dims, start)
    else:  # gzip, bzip2, text: pynrrd decodes it whole
        try:
            data = np.ascontiguousarray(nrrd.read(str(path), index_order="C")[0])
        except (nrrd.NRRDError, OSError, ValueError, EOFError, zlib.error) as e:
            raise InputError(f"{where}: cannot read the NRRD data ({e})")
        if data.shape != dims[::-1]:
            raise InputError(f"{where}: NRRD data has shape {data.shape[::-1]}, not {dims}")
        read = lambda z0, z1: data[z0:z1]  # noqa: E731
    return Volume("nrrd", [where], dims, np.dtype(dt).name, spacing, read,
                  frame, direction, origin)


# -- NIfTI ----------------------------------------------------------------------------------------

def open_nifti(path: Path) -> Volume:
    import nibabel as nib

    where = str(path)
    try:
        img = nib.load(str(path), mmap=False, keep_file_open=True)  # read slabs, do not map
        if not isinstance(img, (nib.Nifti1Image, nib.Nifti2Image)):
            raise InputError(f"{where}: not a NIfTI image ({type(img).__name__})")
        dt = img.get_data_dtype()
    except (nib.filebasedimages.ImageFileError, OSError, ValueError, EOFError,
            nib.spatialimages.HeaderDataError) as e:
        raise InputError(f"{where}: not a readable NIfTI file ({e})")
    _check_dtype(dt, where)
    shape = img.shape
    while len(shape) > 3 and shape[-1] == 1:
        shape = shape[:-1]
    if len(shape) != 3:
        raise InputError(f"{where}: shape {shape}: a volume needs exactly 3 dimensions")
    dims = _check_dims(shape, where)
    extra = (0,) * (len(img.shape) - 3)
    spacing = _check_spacing(img.header.get_zooms()[:3], where)
    affine = img.affine
    _, direction = _frame(affine[:3, :3])
    # With neither a qform nor an sform code, nibabel's affine is a guess from the zooms (Analyze's
    # radiological default), no orientation the file states.
    coded = int(img.header["qform_code"]) > 0 or int(img.header["sform_code"]) > 0
    proxy = img.dataobj
    slope, inter = (float(v) for v in (getattr(proxy, "slope", 1.0), getattr(proxy, "inter", 0.0)))
    scaling = {} if (slope, inter) == (1.0, 0.0) else {
        "x": "stored value * slope + intercept (NIfTI scl_slope/scl_inter)",
        "slope": slope, "intercept": inter}

    def read(z0: int, z1: int) -> np.ndarray:
        try:
            block = np.asarray(proxy[(slice(None), slice(None), slice(z0, z1), *extra)])
        except (OSError, ValueError, EOFError, zlib.error) as e:
            raise InputError(f"{where}: cannot read slices {z0}..{z1 - 1} ({e})")
        return block.transpose(2, 1, 0)

    return Volume("nifti", [where], dims, dt.name, spacing, read, "RAS" if coded else "unknown",
                  direction, tuple(float(v) for v in affine[:3, 3]), scaling=scaling)


# -- DICOM ----------------------------------------------------------------------------------------

def _first(value) -> float:
    """A DICOM value that may be multi-valued (WindowCenter 40\\400): the first."""
    try:
        return float(value[0])
    except TypeError:
        return float(value)


def _folder_slices(folder: Path, root: Path | None) -> list[Path]:
    """The files of a DICOM folder, in name order; one that leads out of the root is refused."""
    files = []
    for f in sorted(folder.iterdir()):
        if f.name.startswith(".") or f.name.upper() == "DICOMDIR":
            continue
        if root is not None and not inside(f, root):
            raise InputError(f"{f}: a link to a file outside the input root, not followed")
        if f.is_file():
            files.append(f)
    return files


def open_dicom(paths: list[Path], root: Path | None = None) -> Volume:
    import pydicom
    from pydicom.errors import InvalidDicomError

    where_all = str(paths[0]) if len(paths) == 1 else f"{paths[0].parent}/"
    files: list[Path] = []
    for p in paths:
        if p.is_dir():
            files += _folder_slices(p, root)
        else:
            files.append(p)
    slices = []
    for f in files:
        try:
            ds = pydicom.dcmread(f, stop_before_pixels=True)
        except (InvalidDicomError, OSError, EOFError, ValueError) as e:
            if len(paths) == 1 and paths[0].is_dir():
                continue  # a stray file in the series folder
            raise InputError(f"{f}: not a readable DICOM file ({e})")
        if "PixelData" not in ds and "Rows" not in ds:
            continue
        slices.append((f, ds))
    if not slices:
        raise InputError(f"{where_all}: no DICOM image slices found")

    f0, d0 = slices[0]
    series = d0.get("SeriesInstanceUID")
    orient = d0.get("ImageOrientationPatient")
    if orient is None or "ImagePositionPatient" not in d0:
        raise InputError(f"{f0}: no ImagePositionPatient/ImageOrientationPatient, cannot order the slices")
    orient = np.array([float(v) for v in orient])
    rows, cols = int(d0.Rows), int(d0.Columns)
    if int(d0.get("SamplesPerPixel", 1)) != 1:
        raise InputError(f"{f0}: {d0.SamplesPerPixel} samples per pixel "
                         f"({d0.get('PhotometricInterpretation', '')}): RGB is not supported")
    for f, ds in slices[1:]:
        if ds.get("SeriesInstanceUID") != series:
            raise InputError(f"{f}: mixed series: SeriesInstanceUID {ds.get('SeriesInstanceUID')} "
                             f"is not {series} of {f0.name}")
        if (int(ds.Rows), int(ds.Columns)) != (rows, cols):
            raise InputError(f"{f}: mixed series: {ds.Columns}x{ds.Rows} pixels, "
                             f"not {cols}x{rows} as {f0.name}")
        o = ds.get("ImageOrientationPatient")
        if o is None or "ImagePositionPatient" not in ds or \
                not np.allclose([float(v) for v in o], orient, atol=1e-4):
            raise InputError(f"{f}: mixed series: ImageOrientationPatient differs from {f0.name}")
        if int(ds.get("SamplesPerPixel", 1)) != 1:
            raise InputError(f"{f}: RGB is not supported")

    row_dir, col_dir = orient[:3], orient[3:]
    normal = np.cross(row_dir, col_dir)
    pos = np.array([[float(v) for v in ds.ImagePositionPatient] for _, ds in slices])
    order = np.argsort(pos @ normal, kind="stable")
    slices = [slices[i] for i in order]
    depth = (pos @ normal)[order]
    gaps = np.diff(depth)
    if len(slices) < 2:
        raise InputError(f"{where_all}: 1 slice: a volume needs at least 2")
    median = float(np.median(gaps))
    if median <= 0:
        raise InputError(f"{where_all}: slices share their positions, cannot stack them")
    for i, g in enumerate(gaps):
        if g > 1.5 * median:
            raise InputError(f"{slices[i + 1][0]}: missing slices: a gap of {g:.3g} mm after "
                             f"{slices[i][0].name}, the median spacing is {median:.3g} mm")
        if g < median / 1.5:
            raise InputError(f"{slices[i + 1][0]}: uneven slices: {g:.3g} mm from {slices[i][0].name}, "
                             f"the median spacing is {median:.3g} mm (two series mixed?)")
    ps = d0.get("PixelSpacing", [1, 1])
    spacing = _check_spacing((float(ps[1]), float(ps[0]), median), str(f0))
    dims = _check_dims((cols, rows, len(slices)), where_all)
    slopes = [float(ds.get("RescaleSlope", 1) or 1) for _, ds in slices]
    intercepts = [float(ds.get("RescaleIntercept", 0) or 0) for _, ds in slices]
    scaled = any(s != 1 for s in slopes) or any(i != 0 for i in intercepts)
    window = None
    if d0.get("WindowCenter") is not None and d0.get("WindowWidth") is not None:
        c, w = _first(d0.WindowCenter), _first(d0.WindowWidth)
        if math.isfinite(c) and math.isfinite(w) and w > 0:
            window = (c - w / 2, c + w / 2)
    bits, signed = int(d0.get("BitsAllocated", 16)), int(d0.get("PixelRepresentation", 0))
    if bits not in (8, 16, 32):
        raise InputError(f"{f0}: {bits} bits allocated per pixel is not supported")
    source_dtype = f"{'int' if signed else 'uint'}{bits}"

    def read(z0: int, z1: int) -> np.ndarray:
        out = np.empty((z1 - z0, rows, cols), np.float64 if scaled else source_dtype)
        for k in range(z0, z1):
            f = slices[k][0]
            try:
                px = pydicom.dcmread(f).pixel_array
            except Exception as e:  # pydicom raises many kinds for undecodable pixel data
                raise InputError(f"{f}: cannot decode the pixel data ({type(e).__name__}: {e})")
            if px.shape != (rows, cols):
                raise InputError(f"{f}: pixel data of shape {px.shape}, not {rows}x{cols}")
            out[k - z0] = px * slopes[k] + intercepts[k] if scaled else px
        return out

    scaling = {"x": "stored value * slope + intercept (DICOM RescaleSlope/Intercept)",
               "slope": slopes[0], "intercept": intercepts[0]} if scaled else {}
    if scaled and (len(set(slopes)) > 1 or len(set(intercepts)) > 1):
        scaling["per_slice"] = True
    return Volume("dicom", [str(f) for f, _ in slices], dims, source_dtype, spacing, read, "LPS",
                  np.stack([row_dir, col_dir, normal], axis=1).tolist(),
                  tuple(float(v) for v in pos[order[0]]), str(d0.get("Modality", "")), window,
                  scaling)


# -- which reader -------------------------------------------------------------------------------

def _is_dicom(path: Path) -> bool:
    if path.suffix.lower() in (".dcm", ".dicom", ".ima"):
        return True
    with open(path, "rb") as f:
        return f.read(132)[128:132] == b"DICM"


def open_inputs(inputs: list[str], raw: RawOptions, root: Path | None = None) -> Volume:
    """`root`: a resolved folder every input and every file of a DICOM folder must resolve in."""
    paths = [Path(p) for p in inputs]
    for p in paths:
        if root is not None and not inside(p, root):
            raise InputError(f"{p}: outside the input root")
        if not p.exists():
            raise InputError(f"{p}: no such file or directory")
        if not (p.is_dir() or p.is_file()):
            raise InputError(f"{p}: not a regular file or directory")
        if p.is_file():
            try:
                with open(p, "rb"):
                    pass
            except OSError as e:
                raise InputError(f"{p}: cannot be read ({e.strerror})")
    if raw.dims is not None or raw.dtype is not None:
        if len(paths) != 1 or paths[0].is_dir():
            raise InputError(f"{inputs[0]}: raw input is one file")
        return open_raw(paths[0], raw)
    if len(paths) > 1 or paths[0].is_dir():
        return open_dicom(paths, root)
    p = paths[0]
    name = p.name.lower()
    if name.endswith((".nrrd", ".nhdr")):
        return open_nrrd(p)
    if name.endswith((".nii", ".nii.gz")):
        return open_nifti(p)
    if _is_dicom(p):
        return open_dicom(paths, root)
    raise InputError(f"{p}: not a recognised format (expected .nrrd, .nhdr, .nii, .nii.gz, "
                     "DICOM slices, or a raw file with --dims and --dtype)")
