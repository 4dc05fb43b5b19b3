"""Raytrix RayCalibData XML: the calibration file of a multi-focus camera, read into a Camera.

The mapping of SPEC §2 (docs/conventions.md, "Lens types and RayCalibData"):

* ``diameter`` (px) is the lens spacing: ``pitch_x`` (a hexagonal grid's row
  spacing is ``pitch_x * sqrt(3) / 2``).
* ``lens_base_x`` / ``lens_base_y`` (lens units, x right and y up) span the
  lattice: two unit vectors 60 or 120 degrees apart are a hexagonal grid, 90
  degrees a square one.  The lattice direction nearest the image x-axis is
  the row direction: its angle (turned to the screen's y down) plus the
  grid ``rotation`` (radians, counter-clockwise on screen) is the camera's
  ``rotation`` (degrees, clockwise on screen).
* ``offset`` (px) is the centre of the central lens from the image centre,
  x right and y up: at ``(W / 2 + x, H / 2 - y)`` in SPEC §1 coordinates, so
  reading the file needs the raw's shape.  That lens is micro-image (0, 0).
* ``lens_type``: per type its ``offset`` (lens units in the lens_base basis)
  and ``depth_range`` (virtual depth ``v = pitch / M``, which gives
  ``focus_patch``, :func:`focus_patches`).  The type's micro-images are the
  sub-lattice through the central lens *minus* that offset: type ``(1, 0)``
  is the sub-lattice of the central lens's left neighbour (measured, below).

Measured on the real R42 crop (``tests/test_raycalib.py``,
docs/conventions.md):

* the lattice of ``offset`` read with y up lies within 4 px of the
  micro-image centres found from the image (the calibration's, and the
  centre of symmetry of the lens boundaries); read with y down, every other
  row would be half a pitch off;
* per-micro-image sharpness (high-frequency energy against the six
  neighbours) on that scene (patch sizes 4-8, virtual depth 4.5-9: the far
  type's range) is highest on the sub-lattice right of the central lens,
  lowest on the central lens's own: the far type (``(-1, 0)``) is to the
  right and the near type (``(0, 0)``) is the central lens's, so the
  offsets point from a member to the central lens.  Only offsets along
  ``lens_base_x`` occur in the file; the same sign is used along
  ``lens_base_y``.

The file is parsed with :mod:`defusedxml`: entity declarations (the
"billion laughs"), external entities and DTDs are refused before anything
is expanded, and files larger than :data:`MAX_BYTES` are not read.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from holo2d.camera import Camera, LensType
from holo2d.errors import InputError

__all__ = ["read_raycalib", "parse_raycalib", "focus_patches", "is_raycalib", "beside", "camera_keys",
           "MAX_BYTES"]

#: a RayCalibData file is about 2 kB; anything far larger is not one
MAX_BYTES = 1 << 20


def is_raycalib(path) -> bool:
    """Whether a camera file is read as RayCalibData XML (by its ``.xml`` suffix)."""
    return Path(path).suffix.lower() == ".xml"


def _parse(data: bytes, name: str):
    import defusedxml.ElementTree as det
    from defusedxml import DefusedXmlException
    from xml.etree.ElementTree import ParseError
    try:
        return det.fromstring(data, forbid_dtd=True)
    except DefusedXmlException as exc:
        raise InputError(f"camera file '{name}': refused XML ({type(exc).__name__}: entity and "
                         "DTD declarations are not read); give the RayCalibData file itself") from None
    except ParseError as exc:
        raise InputError(f"camera file '{name}': not well-formed XML ({exc})") from None


def _element(parent, path: str, name: str, root_path: str = ""):
    found = parent.find(path)
    if found is None:
        where = f"{root_path}/{path}" if root_path else path
        raise InputError(f"camera file '{name}': RayCalibData has no <{where}> element; "
                         "give a complete Raytrix calibration file or a camera TOML")
    return found


def _number(parent, path: str, name: str, root_path: str = "") -> float:
    text = _element(parent, path, name, root_path).text
    try:
        value = float((text or "").strip())
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        where = f"{root_path}/{path}" if root_path else path
        raise InputError(f"camera file '{name}': <{where}> must be a finite number, got {text!r}")
    return value


def _pair(parent, path: str, name: str, keys=("x", "y"), root_path: str = "") -> tuple:
    node = _element(parent, path, name, root_path)
    sub = f"{root_path}/{path}" if root_path else path
    return tuple(_number(node, k, name, sub) for k in keys)


def focus_patches(depth_ranges, pitch: float) -> list:
    """The ``focus_patch`` of each lens type from its Raytrix depth range (SPEC §2).

    A thin lens focused at patch size ``M_t`` blurs a point at ``M`` by a
    disc of ``|M - M_t|`` px (SPEC §2), linear in ``M = pitch / v``; so two
    types are equally sharp halfway between their focus patches, and a type
    is the sharpest one between those halfway points.  Raytrix's depth ranges
    are such ranges (they tile the depth axis, overlapping by a little, and
    run to v = 1 and v = 100 at the ends: not a depth of field, which would
    be equally wide in ``M`` for every type).  So, in ``M``:

    * the boundary between neighbouring types (sorted by depth) is the middle
      of their overlap (or gap);
    * a type between two boundaries is focused halfway between them;
    * an end type is focused as far beyond its one boundary as its
      neighbour's focus lies on the other side (the boundary halfway).

    With one type, or two, there are not enough boundaries for that: each is
    focused at the middle of its range in ``M`` (the far end of an open range
    taken as ``v = 100``).

    Parameters
    ----------
    depth_ranges : sequence of (v_min, v_max)
        Virtual depths, ``0 < v_min < v_max``.
    pitch : float
        The lens pitch (``diameter``) in px.

    Returns
    -------
    list of float
        ``focus_patch`` per type, in the order given.

    Examples
    --------
    >>> [round(m, 2) for m in focus_patches([(1, 3), (2.8, 4), (3.8, 100)], 34.865)]
    [13.58, 10.49, 7.4]
    """
    ranges = [(float(a), float(b)) for a, b in depth_ranges]
    n = len(ranges)
    # M ranges: larger virtual depth = smaller patch size
    m_rng = [(pitch / min(b, 100.0), pitch / a) for a, b in ranges]
    if n < 3:
        return [0.5 * (lo + hi) for lo, hi in m_rng]
    order = sorted(range(n), key=lambda i: -(m_rng[i][0] + m_rng[i][1]))   # near (large M) first
    bounds = [0.5 * (m_rng[order[j]][0] + m_rng[order[j + 1]][1]) for j in range(n - 1)]
    focus = [0.0] * n
    for j in range(1, n - 1):
        focus[order[j]] = 0.5 * (bounds[j - 1] + bounds[j])
    focus[order[0]] = 2 * bounds[0] - focus[order[1]]
    focus[order[-1]] = 2 * bounds[-1] - focus[order[-2]]
    if min(focus) <= 0:
        raise InputError(f"lens type depth ranges {ranges} give a focus patch <= 0; check the "
                         "depth_range entries of the calibration file")
    return focus


def read_raycalib(path, shape) -> Camera:
    """Read a RayCalibData XML file into a :class:`Camera` (SPEC §2).

    Parameters
    ----------
    path : path-like
    shape : (H, W[, C])
        The raw image's shape: the file's offset is from the image centre.

    Raises
    ------
    InputError
        Unreadable, hostile (entities, DTD), malformed or foreign XML, or a
        missing element (named in the message).
    """
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_BYTES + 1)
    except FileNotFoundError:
        raise InputError(f"cannot read camera file '{path}': file not found") from None
    except OSError as exc:
        raise InputError(f"cannot read camera file '{path}': {exc.strerror or exc}") from None
    if len(data) > MAX_BYTES:
        raise InputError(f"camera file '{path}' is larger than {MAX_BYTES >> 10} kB: not a "
                         "RayCalibData file")
    return parse_raycalib(data, shape, name=str(path))


def parse_raycalib(data, shape, name: str = "<xml>") -> Camera:
    """A :class:`Camera` from the text of a RayCalibData file (see :func:`read_raycalib`).

    Examples
    --------
    >>> xml = '''<RayCalibData version="1.0"><offset><x>2</x><y>3</y></offset>
    ... <diameter>30</diameter><rotation>0</rotation>
    ... <lens_base_x><x>1</x><y>0</y></lens_base_x><lens_base_y><x>0.5</x><y>-0.866025</y></lens_base_y>
    ... </RayCalibData>'''
    >>> cam = parse_raycalib(xml, (300, 400))
    >>> cam.grid, cam.pitch_x, (cam.offset_x, cam.offset_y), cam.lens_types
    ('hex', 30.0, (202.0, 147.0), ())
    """
    if isinstance(data, str):
        data = data.encode()
    root = _parse(data, name)
    tag = root.tag.rsplit("}", 1)[-1]
    if tag != "RayCalibData":
        raise InputError(f"camera file '{name}': the XML root is <{tag}>, not <RayCalibData>; give a "
                         "Raytrix calibration file (.xml) or a camera TOML")
    h, w = int(shape[0]), int(shape[1])
    diameter = _number(root, "diameter", name)
    if diameter <= 0:
        raise InputError(f"camera file '{name}': <diameter> must be positive, got {diameter}")
    rot = _number(root, "rotation", name) if root.find("rotation") is not None else 0.0
    ox, oy = _pair(root, "offset", name)
    # the bases, x right and y up, turned to the screen (y down)
    bx = np.array(_pair(root, "lens_base_x", name)) * (1.0, -1.0)
    by = np.array(_pair(root, "lens_base_y", name)) * (1.0, -1.0)
    nx, ny = float(np.hypot(*bx)), float(np.hypot(*by))
    if not (abs(nx - 1) < 0.02 and abs(ny - 1) < 0.02):
        raise InputError(f"camera file '{name}': lens_base_x/y must be unit vectors (lens units), "
                         f"got lengths {nx:.4f} and {ny:.4f}")
    cos = float(bx @ by)
    if abs(abs(cos) - 0.5) < 0.02:
        grid, step = "hex", 60.0
    elif abs(cos) < 0.02:
        grid, step = "square", 90.0
    else:
        raise InputError(f"camera file '{name}': lens_base_x and lens_base_y are "
                         f"{math.degrees(math.acos(max(-1, min(1, cos)))):.1f} degrees apart; "
                         "a hexagonal grid needs 60 or 120, a square one 90")
    # grid rotation: Raytrix counter-clockwise on screen, holo2d clockwise; the lattice
    # direction nearest the x-axis is the row direction
    turn = -rot
    angle = math.degrees(math.atan2(bx[1], bx[0]) + turn)
    angle = (angle + step / 2) % step - step / 2
    pitch_y = diameter * math.sqrt(3) / 2 if grid == "hex" else diameter
    cam = Camera(pitch_x=diameter, pitch_y=pitch_y, offset_x=w / 2 + ox, offset_y=h / 2 - oy,
                 rotation=angle, grid=grid)
    types = root.findall("lens_type")
    if types:
        cam = cam.replace(lens_types=_lens_types(types, cam, bx, by, turn, name))
    return cam


def _lens_types(nodes, cam: Camera, bx, by, turn: float, name: str) -> tuple:
    """The LensType of each <lens_type> (in ``id`` order), offsets as (k, l) of the camera."""
    def key(node):
        try:
            return float(node.get("id", "nan"))
        except ValueError:
            return math.nan
    nodes = sorted(nodes, key=lambda n: (math.isnan(key(n)), key(n)))
    offsets, ranges = [], []
    for i, node in enumerate(nodes):
        where = f"lens_type[{node.get('id', i)}]"
        offsets.append(_pair(node, "offset", name, root_path=where))
        ranges.append(_pair(node, "depth_range", name, keys=("min", "max"), root_path=where))
        lo, hi = ranges[-1]
        if not 0 < lo < hi:
            raise InputError(f"camera file '{name}': <{where}/depth_range> must satisfy "
                             f"0 < min < max, got {[lo, hi]}")
    focus = focus_patches(ranges, cam.pitch_x)
    c, s = math.cos(turn), math.sin(turn)
    R = np.array([[c, -s], [s, c]])
    t = math.radians(cam.rotation)
    Rc = np.array([[math.cos(t), math.sin(t)], [-math.sin(t), math.cos(t)]])   # inverse
    out = []
    for (u, v), m, rng in zip(offsets, focus, ranges):
        # a member of the type, from the central lens (the offset negated, as measured)
        d = -(R @ (u * bx + v * by)) * cam.pitch_x
        gx, gy = Rc @ d
        l = int(round(gy / cam.pitch_y))
        shift = cam.pitch_x / 2 if (cam.grid == "hex" and l % 2) else 0.0
        k = int(round((gx - shift) / cam.pitch_x))
        if math.hypot(k * cam.pitch_x + shift - gx, l * cam.pitch_y - gy) > 0.1 * cam.pitch_x:
            raise InputError(f"camera file '{name}': lens_type offset ({u:g}, {v:g}) is not on the "
                             "lens lattice")
        out.append(LensType(offset=(k, l), focus_patch=m, depth_range=rng))
    return tuple(out)


def beside(raw) -> Path | None:
    """The RayCalibData file beside a raw (same stem, ``.xml``), or None."""
    try:
        raw = Path(raw)
        xml = raw.with_suffix(".xml")
        return xml if raw.is_file() and xml.is_file() else None
    except (TypeError, ValueError, OSError):
        return None


def camera_keys(path, raw_image) -> dict:
    """The camera keys (SPEC §2) of a RayCalibData file for ``raw_image`` (a prior)."""
    return read_raycalib(path, np.shape(raw_image)).to_dict()
