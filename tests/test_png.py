"""holo2d.png against libpng (imagecodecs) and Pillow: the same pixels both ways."""
import io
import zlib

import imagecodecs
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from holo2d import png
from holo2d.io import read_image, to_float, write_image

# libpng's filter flags: None, Sub, Up, Average, Paeth, and its adaptive choice among all five
FILTERS = {"none": 8, "sub": 16, "up": 32, "average": 64, "paeth": 128, "adaptive": 248}


def images():
    rng = np.random.default_rng(0)
    for dtype in (np.uint8, np.uint16):
        top = np.iinfo(dtype).max
        for shape in ((1, 1), (7, 5), (64, 97), (2, 3, 3), (33, 40, 3)):
            yield rng.integers(0, top + 1, shape, dtype=dtype)
            yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
            smooth = ((np.sin(xx / 7.0) * np.cos(yy / 5.0) + 1) / 2 * top).astype(dtype)
            yield smooth[..., None].repeat(3, -1) if len(shape) == 3 else smooth


@pytest.mark.parametrize("q", list(images()), ids=lambda q: f"{q.dtype}-{'x'.join(map(str, q.shape))}")
def test_encode_gives_the_pixels_back_to_libpng_and_pillow(q):
    data = png.encode(q)
    np.testing.assert_array_equal(imagecodecs.png_decode(data), q)
    if not (q.dtype == np.uint16 and q.ndim == 3):  # Pillow reads 16-bit RGB as 8-bit
        np.testing.assert_array_equal(np.asarray(Image.open(io.BytesIO(data))), q)


@pytest.fixture(params=["one call", "pipelined"])
def inflating(request, monkeypatch):
    """read_float both ways: libdeflate in one call, and ISA-L in a thread beside the filters."""
    if request.param == "pipelined":
        monkeypatch.setattr(png, "ONE_SHOT", 0)
    return request.param


@pytest.mark.parametrize("name", FILTERS)
@pytest.mark.parametrize("q", list(images())[::3], ids=lambda q: f"{q.dtype}-{'x'.join(map(str, q.shape))}")
def test_read_float_is_to_float_of_libpng_for_every_row_filter(q, name, inflating):
    data = imagecodecs.png_encode(q, level=6, filter=FILTERS[name])
    got = png.read_float(data)
    assert got is not None
    want = to_float(imagecodecs.png_decode(data))
    assert got.dtype == np.float32 and got.shape == want.shape
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("can_populate", [True, False])
def test_pipelined_read_with_and_without_populating_pages_ahead(can_populate, monkeypatch):
    """The filter thread faults in the inflater's pages ahead of it where the system can
    (madvise); where it cannot, the inflater's own writes do: the same pixels."""
    monkeypatch.setattr(png, "ONE_SHOT", 0)
    monkeypatch.setattr(png, "_POPULATE", 4096)          # many populated slices
    if not can_populate:
        monkeypatch.setattr(png, "_madvise", [None])
    q = np.random.default_rng(9).integers(0, 65536, (120, 97, 3), dtype=np.uint16)
    data = imagecodecs.png_encode(q, level=6, filter=FILTERS["paeth"])
    if not can_populate:
        assert not png._populate(np.zeros(8192, np.uint8), 0, 8192)
    np.testing.assert_array_equal(png.read_float(data), to_float(q))


def test_other_layouts_and_broken_streams_are_left_to_libpng(inflating):
    rgba = np.zeros((4, 5, 4), np.uint8)
    gray = np.arange(20, dtype=np.uint8).reshape(4, 5)
    buf = io.BytesIO()
    Image.fromarray(gray).convert("P").save(buf, format="PNG")
    palette = buf.getvalue()
    buf = io.BytesIO()
    Image.fromarray(gray).save(buf, format="PNG", transparency=3)   # a tRNS chunk
    transparent = buf.getvalue()
    good = png.encode(np.arange(600, dtype=np.uint16).reshape(20, 30))
    cut = good[:len(good) // 2]
    corrupt = bytearray(good)
    corrupt[60] ^= 0xFF
    for data in (imagecodecs.png_encode(rgba), palette, transparent, cut, bytes(corrupt),
                 b"not a png"):
        assert png.read_float(data) is None


@pytest.mark.parametrize("bits", [8, 16])
@pytest.mark.parametrize("shape", [(37, 53), (64, 45, 3), (1, 1, 3)])
def test_a_float_image_is_encoded_as_its_quantised_levels(bits, shape, monkeypatch):
    """encode(float32, bits): each strip makes its own levels; the bytes of encode(quantise)."""
    from holo2d import threads
    from holo2d.errors import InputError
    from holo2d.io import quantise
    rng = np.random.default_rng(8)
    img = rng.uniform(-0.05, 1.05, shape).astype(np.float32)
    monkeypatch.setattr(png, "STRIP", 500)          # many strips, the Up filter across them
    want = png.encode(quantise(img, bits))
    for n in (1, 3):
        with threads.limited(n):
            assert png.encode(img, bits) == want
    img[-1, -1] = np.nan
    with pytest.raises(InputError, match="NaN or infinite"):
        png.encode(img, bits)


@given(st.binary(max_size=3000), st.binary(max_size=70000), st.integers(0, 3))
@settings(max_examples=60, deadline=None)
def test_adler32_of_strips_combines_into_that_of_the_whole(a, b, skew):
    b = b * (1 + skew)                              # lengths past the modulus 65521 too
    assert png._adler32_combine(zlib.adler32(a), zlib.adler32(b), len(b)) == zlib.adler32(a + b)


def test_encoded_chunks_have_valid_crcs_and_one_stream():
    data = png.encode(np.full((300, 400, 3), 7, np.uint8))
    pos, kinds, stream = 8, [], b""
    while pos < len(data):
        n = int.from_bytes(data[pos:pos + 4], "big")
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        assert int.from_bytes(data[pos + 8 + n:pos + 12 + n], "big") == zlib.crc32(kind + body)
        kinds.append(kind)
        stream += body if kind == b"IDAT" else b""
        pos += 12 + n
    assert kinds[0] == b"IHDR" and kinds[-1] == b"IEND"
    assert len(zlib.decompress(stream)) == 300 * (400 * 3 + 1)


def test_read_image_and_write_image_use_it(tmp_path):
    q = np.random.default_rng(1).integers(0, 65536, (40, 50, 3), dtype=np.uint16)
    path = tmp_path / "a.png"
    path.write_bytes(imagecodecs.png_encode(q, filter=FILTERS["adaptive"]))
    np.testing.assert_array_equal(read_image(path), to_float(q))
    write_image(tmp_path / "b.png", q, bits=16)
    np.testing.assert_array_equal(imagecodecs.png_decode((tmp_path / "b.png").read_bytes()), q)


@pytest.mark.parametrize("q", [np.random.default_rng(3).integers(0, 256, (90, 70, 3), dtype=np.uint8),
                               np.random.default_rng(4).integers(0, 65536, (61, 33), dtype=np.uint16)],
                         ids=["rgb8", "gray16"])
def test_strips_join_into_one_stream_with_the_same_bytes_for_any_thread_count(q, monkeypatch):
    from holo2d import threads
    monkeypatch.setattr(png, "STRIP", 1000)         # many strips, some of a single row
    outputs = []
    for n in (1, 2, 3):
        with threads.limited(n):
            outputs.append(png.encode(q))
    assert outputs[0] == outputs[1] == outputs[2]
    np.testing.assert_array_equal(imagecodecs.png_decode(outputs[0]), q)
    np.testing.assert_array_equal(png.read_float(outputs[0]), to_float(q))
    monkeypatch.setattr(png, "STRIP", 1 << 30)      # one strip: the same pixels
    np.testing.assert_array_equal(imagecodecs.png_decode(png.encode(q)), q)


@pytest.mark.parametrize("name", ["sub", "paeth", "adaptive"])
def test_read_float_in_many_small_bands_and_pieces_is_libpngs(name, monkeypatch):
    monkeypatch.setattr(png, "ONE_SHOT", 0)         # the pipelined path
    monkeypatch.setattr(png, "_BAND", 300)          # bands of one or a few rows
    monkeypatch.setattr(png, "_PIECE", 77)          # the stream handed over in tiny pieces
    q = np.random.default_rng(5).integers(0, 65536, (45, 38, 3), dtype=np.uint16)
    data = imagecodecs.png_encode(q, level=6, filter=FILTERS[name])
    np.testing.assert_array_equal(png.read_float(data), to_float(q))


def test_a_stream_with_more_rows_than_the_header_says_is_refused(inflating):
    q = np.arange(200, dtype=np.uint8).reshape(10, 20)
    data = png.encode(q)
    short = bytearray(data)
    short[20:24] = (5).to_bytes(4, "big")           # IHDR height 5 of 10 rows
    short[29:33] = zlib.crc32(bytes(short[12:29])).to_bytes(4, "big")
    assert png.read_float(bytes(short)) is None
