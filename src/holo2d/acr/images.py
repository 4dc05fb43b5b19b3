"""Checking stimulus files: only images a browser shows, decoded in full by Pillow.

A checked image is kept as a file (``source``) with its SHA-256, not in memory,
so that a study of many large images is created one image at a time.
"""
from __future__ import annotations

import hashlib
import io
import unicodedata
import warnings
from dataclasses import dataclass
from pathlib import Path

from holo2d.errors import InputError

__all__ = ["CheckedImage", "check_file", "check_image", "check_image_name",
           "read_stored", "stored_problem", "StoredFileCache", "MAX_IMAGE_BYTES",
           "BROWSER_FORMATS"]

#: Pillow format -> (file suffix, media type); formats every browser displays
BROWSER_FORMATS = {
    "PNG": (".png", "image/png"),
    "JPEG": (".jpg", "image/jpeg"),
    "BMP": (".bmp", "image/bmp"),
    "GIF": (".gif", "image/gif"),
    "WEBP": (".webp", "image/webp"),
}
MAX_IMAGE_BYTES = 64 * 1024 * 1024
MAX_PIXELS = 80_000_000


@dataclass(frozen=True)
class CheckedImage:
    """An image that passed :func:`check_image`: its name, file, digest and format."""

    name: str
    source: Path | None
    sha256: str
    suffix: str
    media_type: str
    width: int
    height: int


def check_image_name(name: str) -> str:
    """The bare file name, refused when empty, hidden, a path or with control characters."""
    name = unicodedata.normalize("NFC", name or "")
    if "/" in name or "\\" in name:
        raise InputError(f"image name {name!r} contains a path separator; upload plain files")
    if not name or name in (".", "..") or name.startswith("."):
        raise InputError(f"image name {name!r} is empty or hidden; give the file a plain name")
    if any(unicodedata.category(c).startswith("C") for c in name):
        raise InputError(f"image name {name!r} contains control characters; rename the file")
    if len(name) > 200:
        raise InputError(f"image name {name[:40]!r}... is longer than 200 characters; "
                         "rename the file")
    return name


def check_file(path, name: str | None = None) -> CheckedImage:
    """:func:`check_image` of the file ``path`` (named ``name``, default its file name)."""
    path = Path(path)
    name = path.name if name is None else name
    size = path.stat().st_size
    if size > MAX_IMAGE_BYTES:
        raise InputError(f"{name}: {size / 2**20:.0f} MiB is more than the "
                         f"{MAX_IMAGE_BYTES // 2**20} MiB an image may have; shrink it")
    checked = check_image(name, path.read_bytes())
    return CheckedImage(checked.name, path, *[getattr(checked, k) for k in
                                              ("sha256", "suffix", "media_type", "width",
                                               "height")])


def check_image(name: str, data: bytes) -> CheckedImage:
    """Decode ``data`` with Pillow and accept it only as a PNG/JPEG/BMP/GIF/WebP image.

    The whole image is decoded, so a truncated or corrupt file is refused, and
    so is a file over 64 MiB or 80 megapixels (a decompression bomb).  The
    result has no ``source`` (see :func:`check_file`).
    """
    from PIL import Image, UnidentifiedImageError

    name = check_image_name(name)
    if len(data) > MAX_IMAGE_BYTES:
        raise InputError(f"{name}: {len(data) / 2**20:.0f} MiB is more than the "
                         f"{MAX_IMAGE_BYTES // 2**20} MiB an image may have; shrink it")
    if not data:
        raise InputError(f"{name}: the file is empty; upload an image")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(io.BytesIO(data)) as im:
                fmt = im.format
                width, height = im.size
                if width * height > MAX_PIXELS:
                    raise InputError(f"{name}: {width}x{height} px is more than "
                                     f"{MAX_PIXELS // 10**6} megapixels; scale it down")
                im.verify()
            with Image.open(io.BytesIO(data)) as im:
                im.load()
    except InputError:
        raise
    except UnidentifiedImageError:
        raise InputError(f"{name}: not an image Pillow can read; upload PNG, JPEG, BMP, "
                         "GIF or WebP files") from None
    except (Image.DecompressionBombError, Image.DecompressionBombWarning):
        raise InputError(f"{name}: the image is too large (decompression bomb check); "
                         "scale it down") from None
    except Exception as exc:  # truncated / corrupt data: Pillow raises many kinds
        raise InputError(f"{name}: the image is damaged ({exc}); export it again") from None
    if fmt not in BROWSER_FORMATS:
        raise InputError(f"{name}: {fmt} images are not shown by browsers; convert it "
                         "to PNG (lossless)")
    suffix, media_type = BROWSER_FORMATS[fmt]
    return CheckedImage(name, None, hashlib.sha256(data).hexdigest(), suffix, media_type,
                        width, height)


def _sha256_of(path: Path) -> tuple[bytes, str]:
    data = path.read_bytes()
    return data, hashlib.sha256(data).hexdigest()


def read_stored(path, sha256: str) -> tuple[bytes | None, str | None]:
    """The bytes of a study's stored image file, checked against its SHA-256.

    Returns ``(data, None)`` for an intact file, ``(None, problem)`` for a
    missing, unreadable or changed one (``problem`` is one line for the
    operator).  The bytes served are the bytes checked.
    """
    path = Path(path)
    try:
        data, digest = _sha256_of(path)
    except FileNotFoundError:
        return None, f"the file {path} is missing"
    except OSError as exc:
        return None, f"the file {path} cannot be read ({exc.strerror})"
    if digest != sha256:
        return None, (f"the file {path} was changed after the study was created "
                      "(its SHA-256 differs)")
    return data, None


class StoredFileCache:
    """Stored files known intact, by their stat: the quick check before an image is served.

    :meth:`known_good` asks only ``stat`` (no read); :meth:`check` hashes the
    file and remembers an intact one.  The full check still runs when the
    image itself is sent (:func:`read_stored`).
    """

    def __init__(self):
        self._ok: dict[str, tuple] = {}

    @staticmethod
    def _key(path: Path, sha256: str):
        try:
            st = path.stat()
        except OSError:
            return None
        return (st.st_size, st.st_mtime_ns, st.st_ino, sha256)

    def known_good(self, path, sha256: str) -> bool:
        key = self._key(Path(path), sha256)
        return key is not None and self._ok.get(str(path)) == key

    def check(self, path, sha256: str) -> str | None:
        """:func:`stored_problem`, remembering an intact file."""
        path = Path(path)
        key = self._key(path, sha256)
        problem = stored_problem(path, sha256)
        if problem is None and key is not None:
            self._ok[str(path)] = key
        else:
            self._ok.pop(str(path), None)
        return problem


def stored_problem(path, sha256: str) -> str | None:
    """None when the stored file ``path`` is intact, else what is wrong (one line)."""
    return read_stored(path, sha256)[1]
