"""Reading and writing images and frame sequences (SPEC §1).

In memory an image is ``float32`` in [0, 1], shaped ``(H, W)`` or ``(H, W, 3)``
(alpha is dropped).  Files: PNG (8/16 bit, via imagecodecs), TIFF (8/16 bit and
float, via tifffile), BMP and JPEG (via Pillow).  Writing is atomic: the image
goes to a temporary file in the target folder which is then renamed, so a
failed or interrupted write never leaves a partial file, and an input is never
overwritten.
"""
from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Iterator

import numpy as np

from holo2d.errors import InputError
from holo2d.levels import CHUNK, quantise, to_float  # noqa: F401 -- part of this module's API

READ_SUFFIXES = (".png", ".tif", ".tiff", ".bmp", ".jpg", ".jpeg")
WRITE_SUFFIXES = (".png", ".tif", ".tiff", ".bmp")

__all__ = ["read_image", "write_image", "read_sequence", "sequence_paths",
           "atomic_write", "atomic_path", "check_output_path", "tagged_path", "refuse_existing", "check_new", "to_float", "read_text",
           "quantise", "encode_image"]


def _png_header(data: bytes):
    """``(width, height, bit depth, colour type, interlace)`` of PNG bytes, or None."""
    if data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR" or len(data) < 29:
        return None
    return (int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big"),
            data[24], data[25], data[28])


def _decode(path: Path, as_float: bool = False, data: bytes | None = None) -> np.ndarray:
    """The file's pixels: its integers, or (``as_float``, gray or RGB 8/16-bit PNGs
    only) already the ``float32`` image of :func:`to_float`.  ``data``: the PNG file's
    bytes, when they were read already."""
    suffix = path.suffix.lower()
    if suffix == ".png":
        import imagecodecs
        if data is None:
            data = path.read_bytes()
        header = _png_header(data)
        if header is not None:
            w, h = header[:2]
            if w == 0 or h == 0:
                raise InputError(f"cannot use '{path}': image is empty ({w}x{h} px)")
            if as_float:  # gray/RGB 8/16-bit: straight into float32 (ISA-L, compiled filters)
                from holo2d import png
                image = png.read_float(data)
                if image is not None:
                    return image
        return imagecodecs.png_decode(data)
    if suffix in (".tif", ".tiff"):
        import tifffile
        return tifffile.imread(path)
    from PIL import Image
    with Image.open(path) as im:
        im.load()
        if im.mode in ("P", "CMYK", "YCbCr", "LA", "PA", "1"):
            im = im.convert("RGBA" if "A" in im.mode or im.mode == "P" else "RGB")
        return np.asarray(im)


def read_image(path, *, data: bytes | None = None) -> np.ndarray:
    """Read an image file into ``float32`` [0, 1], gray ``(H, W)`` or RGB ``(H, W, 3)``.

    Parameters
    ----------
    path : str or Path
        A PNG, TIFF, BMP or JPEG file, 8 or 16 bit, gray, RGB or RGBA.
    data : bytes, optional
        The PNG file's bytes, read already (the command line reads them while
        the interpreter loads its modules); the file is still checked.

    Returns
    -------
    image : (H, W[, 3]) float32 array
        Values in [0, 1]; 16-bit files keep their full precision.

    Raises
    ------
    InputError
        When the file is missing, not an image, truncated or empty.

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "a.png")
    >>> write_image(p, np.full((4, 6), 0.5, np.float32), bits=16)
    >>> read_image(p).shape
    (4, 6)
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"cannot read '{path}': file not found; check the path")
    if path.is_dir():
        raise InputError(f"cannot read '{path}': it is a folder, not an image file")
    if path.suffix.lower() not in READ_SUFFIXES:
        raise InputError(f"cannot read '{path}': unsupported file type '{path.suffix}'; "
                         f"use one of {', '.join(READ_SUFFIXES)}")
    if path.stat().st_size == 0:
        raise InputError(f"cannot read '{path}': the file is empty")
    try:
        raw = _decode(path, as_float=True, data=data)
    except InputError:
        raise
    except Exception:  # decoders raise many types for corrupt data
        raise InputError(f"cannot read '{path}': not a valid or complete "
                         f"{path.suffix.lstrip('.').upper()} image; "
                         "re-export or re-download the file") from None
    if raw.dtype == np.float32 and path.suffix.lower() == ".png":
        return raw                 # converted while decoding (:func:`holo2d.png.read_float`)
    try:
        return to_float(raw)
    except InputError as exc:
        raise InputError(f"cannot use '{path}': {exc}") from None


def read_text(path, what: str, expect: str, save_as: str = "UTF-8") -> str:
    """Read a UTF-8 text file (a BOM is dropped), with one-line errors.

    ``what`` names the file in messages ("votes file"), ``expect`` says what
    to give instead ("a CSV with the header subject,image,vote") and
    ``save_as`` how to re-save a file that is not UTF-8.
    """
    path = Path(path)
    try:
        return path.read_bytes().decode("utf-8-sig")
    except FileNotFoundError:
        raise InputError(f"{what} {path} not found; give {expect}") from None
    except IsADirectoryError:
        raise InputError(f"{what} {path} is a folder; give {expect.split(' with ')[0]}") from None
    except UnicodeDecodeError:
        raise InputError(f"{what} {path} is not UTF-8 text; save it as {save_as}") from None


def check_output_path(out, inputs=(), suffixes=WRITE_SUFFIXES) -> Path:
    """Validate an output path before any work is done.

    Refuses a suffix not in ``suffixes`` (default the image types; None: any
    name), a folder that does not exist, and a path that is one of the
    ``inputs`` (holo2d never overwrites its input).
    """
    out = Path(out)
    if suffixes is not None and out.suffix.lower() not in suffixes:
        raise InputError(f"cannot write '{out}': unsupported output type '{out.suffix}'; "
                         f"use one of {', '.join(suffixes)}")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"cannot write '{out}': folder '{parent}' does not exist; create it first")
    for inp in inputs:
        if inp is not None and Path(inp).exists() and out.exists() and os.path.samefile(out, inp):
            raise InputError(f"cannot write '{out}': it is the input file; choose another output path")
        if inp is not None and Path(inp).resolve() == out.resolve():
            raise InputError(f"cannot write '{out}': it is the input file; choose another output path")
    return out


def tagged_path(path, tag: str) -> Path:
    """``out.png`` -> ``out_<tag>.png`` (the output of one view, one focus, ...); ``''``: as is."""
    path = Path(path)
    return path if not tag else path.with_name(f"{path.stem}_{tag}{path.suffix}")


def refuse_existing(path) -> None:
    """Raise the one-line error for an output that exists (replaced only with ``--overwrite``)."""
    raise InputError(f"'{path}' already exists; holo2d does not overwrite it unless told: "
                     "give --overwrite (-y) to replace it, or choose another output name")


def check_new(path, overwrite: bool = False) -> None:
    """The one overwrite rule of every output: an existing ``path`` is refused unless ``overwrite``.

    An empty folder counts as absent (a folder made for a sequence's frames).
    """
    path = Path(path)
    if overwrite or not path.exists() or (path.is_dir() and not any(path.iterdir())):
        return
    refuse_existing(path)


def _new_beside(path: Path, suffix: str):
    """A new, empty file ``.<name>.<random><suffix>`` beside ``path``, mode 0600: ``(fd, name)``.

    :func:`tempfile.mkstemp`'s rule (``O_EXCL``, another name on a clash), without
    importing :mod:`tempfile` and its imports on every write (3-4 ms of a command).
    """
    folder = path.parent if str(path.parent) else Path(".")
    for _ in range(100):
        name = os.fspath(folder / f".{path.name}.{os.urandom(6).hex()}{suffix}")
        try:
            return os.open(name, os.O_RDWR | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0),
                           0o600), name
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary name beside '{path}'")


@contextlib.contextmanager
def atomic_path(path, suffix: str = ".part") -> Iterator[Path]:
    """A temporary path beside ``path`` that becomes ``path`` when the block succeeds.

    The caller writes the file at the yielded path (by any library); on
    success it gets a normal file's mode and is renamed over ``path`` in one
    step, on any error (a full disk included) it is removed, so ``path`` is
    never left half-written.
    """
    path = Path(path)
    fd, tmp = _new_beside(path, suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give a normal file's mode
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write(path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def encode_image(image, suffix: str, bits: int = 8) -> bytes:
    """Encode an image (float [0, 1] or uint8/uint16) as PNG, TIFF or BMP bytes."""
    suffix = suffix.lower()
    if bits not in (8, 16):
        raise InputError(f"bit depth {bits} is not supported; use 8 or 16")
    if suffix == ".bmp" and bits != 8:
        raise InputError("BMP holds 8 bits per channel only; use PNG or TIFF for 16 bits")
    a = np.asarray(image)
    if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] != 3) or a.size == 0:
        raise InputError(f"cannot write an image of shape {a.shape}: give a gray (H, W) or "
                         "RGB (H, W, 3) image with at least one pixel")
    if suffix == ".png":           # levels, Up filter, ISA-L deflate in parallel strips (holo2d.png)
        from holo2d import png
        if a.dtype == np.float32 and a.flags.c_contiguous:
            return png.encode(a, bits)  # quantised strip by strip: no whole integer copy
        return png.encode(quantise(a, bits))
    q = quantise(image, bits)
    if suffix in (".tif", ".tiff"):
        import io as _io
        import tifffile
        buf = _io.BytesIO()
        tifffile.imwrite(buf, q, photometric="rgb" if q.ndim == 3 else "minisblack")
        return buf.getvalue()
    if suffix == ".bmp":
        import io as _io
        from PIL import Image
        buf = _io.BytesIO()
        Image.fromarray(q).save(buf, format="BMP")
        return buf.getvalue()
    raise InputError(f"unsupported output type '{suffix}'; use one of {', '.join(WRITE_SUFFIXES)}")


def write_image(path, image, bits: int = 8, *, inputs=()) -> None:
    """Write ``image`` to ``path`` (PNG/TIFF in 8 or 16 bits, BMP in 8), atomically.

    Parameters
    ----------
    path : str or Path
        Output file; its suffix picks the format.  Its folder must exist.
    image : (H, W[, 3]) array
        Float in [0, 1] (clipped) or uint8/uint16.
    bits : {8, 16}
        Bits per channel in the file.
    inputs : sequence of paths
        Files that must not be overwritten (the command's inputs).
    """
    path = check_output_path(path, inputs)
    atomic_write(path, encode_image(image, path.suffix, bits))


def sequence_paths(source) -> list[Path]:
    """The sorted frame files of a sequence given as a folder or a glob pattern."""
    source = str(source)
    if os.path.isdir(source):
        paths = [p for p in sorted(Path(source).iterdir())
                 if p.suffix.lower() in READ_SUFFIXES and not p.name.startswith(".")]
    else:   # a glob: its image files (folders, other files and hidden files left out)
        import glob

        paths = [Path(p) for p in sorted(glob.glob(source))]
        paths = [p for p in paths if p.is_file() and p.suffix.lower() in READ_SUFFIXES
                 and not p.name.startswith(".")]
    if not paths:
        raise InputError(f"no image frames found in '{source}'; give a folder of frames "
                         "or a glob such as 'frames/*.png'")
    return paths


def read_sequence(source) -> Iterator[np.ndarray]:
    """Iterate over the frames of an image sequence, one in memory at a time.

    Parameters
    ----------
    source : str or Path
        A folder (its image files in name order) or a glob pattern.

    Yields
    ------
    frame : (H, W[, 3]) float32 array
    """
    for p in sequence_paths(source):
        yield read_image(p)
