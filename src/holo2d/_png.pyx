# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Compiled core of :mod:`holo2d.png`: PNG row filters (ISO/IEC 15948, §9), and levels.

Reading, each row's filter (None, Sub, Up, Average, Paeth) is undone and the
row's samples are written as float32 in [0, 1] (``v / 255`` or ``v /
65535``: :func:`holo2d.io.to_float`'s values), one pass over the inflated
data.  Writing, every row gets the Up filter (its bytes minus the row
above's), computed from the big-endian samples, one pass.  Before that, a
float32 image's samples become 8- or 16-bit levels in one pass
(:func:`quantise_float`, for :func:`holo2d.io.quantise`).
"""
cimport cython
from libc.string cimport memcpy, memset


cdef inline int _iabs(int x) noexcept nogil:
    return x if x >= 0 else -x


cdef inline unsigned char _paeth(int a, int b, int c) noexcept nogil:
    """The Paeth predictor of §9.4: the one of a (left), b (up), c (up-left) nearest a + b - c."""
    cdef int pa = _iabs(b - c)
    cdef int pb = _iabs(a - c)
    cdef int pc = _iabs(a + b - 2 * c)
    if pa <= pb and pa <= pc:
        return <unsigned char>a
    return <unsigned char>(b if pb <= pc else c)


cdef extern from *:
    """
    /* The Paeth reconstruction of one row (ISO/IEC 15948 §9.4), branch-free, with the
       bytes per pixel a compile-time constant: the BPP bytes of a pixel are independent
       of each other (only the pixel to the left is needed), so the compiler keeps them
       in registers side by side. */
    static inline unsigned char holo2d_paeth(int a, int b, int c) {
        int p = b - c, q = a - c;
        int pa = p < 0 ? -p : p, pb = q < 0 ? -q : q, pc = p + q < 0 ? -(p + q) : p + q;
        int bc = pb <= pc ? b : c;
        return (unsigned char)(pa <= pb && pa <= pc ? a : bc);
    }
    #define HOLO2D_PAETH_ROW(BPP)                                                        \
    static void holo2d_paeth_row_##BPP(unsigned char *cur, const unsigned char *prev,   \
                                       Py_ssize_t n) {                                  \
        Py_ssize_t i, k;                                                                \
        for (k = 0; k < BPP && k < n; k++) cur[k] = (unsigned char)(cur[k] + prev[k]); \
        for (i = BPP; i + BPP <= n; i += BPP)                                           \
            for (k = 0; k < BPP; k++)                                                   \
                cur[i + k] = (unsigned char)(cur[i + k] + holo2d_paeth(                 \
                    cur[i + k - BPP], prev[i + k], prev[i + k - BPP]));                 \
    }
    HOLO2D_PAETH_ROW(1)
    HOLO2D_PAETH_ROW(2)
    /* RGB pixels (3 or 6 bytes): the bytes of a pixel side by side in the 16-bit lanes of one
       vector (SSE2 on any x86-64), the predictor of all of them at once with masks; the
       same integers as holo2d_paeth, byte by byte. */
    typedef short holo2d_v8s __attribute__((vector_size(16)));
    typedef unsigned char holo2d_v8b __attribute__((vector_size(8)));
    /* a pixel's bytes in lanes 0 .. bpp - 1: one 8-byte load where 8 bytes lie inside the
       row (lanes bpp .. 7 then hold the next pixel's, computed alongside and never stored),
       else byte by byte (a partial load through memory would stall the next full one) */
    static inline holo2d_v8s holo2d_load_px(const unsigned char *p, int bpp, int whole) {
        holo2d_v8b x = {0};
        if (whole)
            memcpy(&x, p, 8);
        else
            for (int k = 0; k < bpp; k++)
                x[k] = p[k];
        return __builtin_convertvector(x, holo2d_v8s);
    }
    static inline holo2d_v8s holo2d_vabs(holo2d_v8s x) {
        const holo2d_v8s m = x < 0;
        return (x & ~m) | (-x & m);
    }
    #define HOLO2D_PAETH_ROW_V(BPP)                                                      \
    static void holo2d_paeth_row_##BPP(unsigned char *cur, const unsigned char *prev,   \
                                       Py_ssize_t n) {                                  \
        Py_ssize_t i, k;                                                                \
        for (k = 0; k < BPP && k < n; k++) cur[k] = (unsigned char)(cur[k] + prev[k]); \
        if (n < 2 * BPP) return;                                                        \
        holo2d_v8s a = holo2d_load_px(cur, BPP, n >= 8);                                \
        holo2d_v8s c = holo2d_load_px(prev, BPP, n >= 8);                               \
        const holo2d_v8s low = {255, 255, 255, 255, 255, 255, 255, 255};                \
        for (i = BPP; i + BPP <= n; i += BPP) {                                         \
            const int whole = i + 8 <= n;                                               \
            const holo2d_v8s b = holo2d_load_px(prev + i, BPP, whole);                  \
            const holo2d_v8s x = holo2d_load_px(cur + i, BPP, whole);                   \
            const holo2d_v8s p = b - c, q = a - c;                                      \
            const holo2d_v8s pa = holo2d_vabs(p), pb = holo2d_vabs(q);                  \
            const holo2d_v8s pc = holo2d_vabs(p + q);                                   \
            const holo2d_v8s m1 = pb <= pc, m2 = (pa <= pb) & (pa <= pc);               \
            const holo2d_v8s bc = (b & m1) | (c & ~m1);                                 \
            const holo2d_v8s pred = (a & m2) | (bc & ~m2);                              \
            a = (x + pred) & low;                                                       \
            const holo2d_v8b out = __builtin_convertvector(a, holo2d_v8b);              \
            for (k = 0; k < BPP; k++)                                                   \
                cur[i + k] = out[k];                                                    \
            c = b;                                                                      \
        }                                                                               \
    }
    HOLO2D_PAETH_ROW_V(3)
    HOLO2D_PAETH_ROW_V(6)
    """
    void holo2d_paeth_row_1(unsigned char *cur, const unsigned char *prev, Py_ssize_t n) noexcept nogil
    void holo2d_paeth_row_2(unsigned char *cur, const unsigned char *prev, Py_ssize_t n) noexcept nogil
    void holo2d_paeth_row_3(unsigned char *cur, const unsigned char *prev, Py_ssize_t n) noexcept nogil
    void holo2d_paeth_row_6(unsigned char *cur, const unsigned char *prev, Py_ssize_t n) noexcept nogil


cdef int _unfilter_row(unsigned char *cur, const unsigned char *prev, Py_ssize_t n, int bpp,
                       int ft) noexcept nogil:
    """Undo filter ``ft`` of one row in place (``prev``: the row above, unfiltered)."""
    cdef Py_ssize_t i
    if ft == 0:
        return 0
    if ft == 1:
        for i in range(bpp, n):
            cur[i] = <unsigned char>(cur[i] + cur[i - bpp])
    elif ft == 2:
        for i in range(n):
            cur[i] = <unsigned char>(cur[i] + prev[i])
    elif ft == 3:
        for i in range(bpp):
            cur[i] = <unsigned char>(cur[i] + (prev[i] >> 1))
        for i in range(bpp, n):
            cur[i] = <unsigned char>(cur[i] + ((cur[i - bpp] + prev[i]) >> 1))
    elif ft == 4 and bpp in (1, 2, 3, 6):  # rows are whole pixels: n % bpp == 0
        if bpp == 1:
            holo2d_paeth_row_1(cur, prev, n)
        elif bpp == 2:
            holo2d_paeth_row_2(cur, prev, n)
        elif bpp == 3:
            holo2d_paeth_row_3(cur, prev, n)
        else:
            holo2d_paeth_row_6(cur, prev, n)
    elif ft == 4:
        for i in range(bpp):
            cur[i] = <unsigned char>(cur[i] + prev[i])  # Paeth(0, b, 0) = b
        for i in range(bpp, n):
            cur[i] = <unsigned char>(cur[i] + _paeth(cur[i - bpp], prev[i], prev[i - bpp]))
    else:
        return -1
    return 0


def unfilter_to_float(const unsigned char[::1] data, Py_ssize_t offset, float[::1] out,
                      Py_ssize_t y0, Py_ssize_t y1, Py_ssize_t row_bytes, int bpp, int depth,
                      unsigned char[::1] state):
    """Undo the row filters of rows ``y0 <= y < y1`` and write their samples into ``out`` as float32.

    ``data[offset:]`` holds the image's rows, each a filter-type byte and
    ``row_bytes`` bytes (8- or 16-bit big-endian samples, ``bpp`` bytes per
    pixel); only rows ``y0 .. y1 - 1`` are read.  ``data`` may be the bytes of
    ``out`` itself, with the rows in its tail: each row is copied out before
    its floats are written, and the floats of row ``y`` end before the bytes
    of row ``y + 1`` begin.  ``state`` (``2 * row_bytes + 2`` bytes) carries
    the unfiltered row ``y0 - 1`` in, and row ``y1 - 1`` out, so that bands of
    rows can be undone as the inflated data arrives (zeros before row 0).
    Returns -1, or the first row whose filter type is unknown.
    """
    cdef Py_ssize_t per = row_bytes if depth == 8 else row_bytes // 2
    cdef unsigned char *prev = &state[0]
    cdef unsigned char *cur = &state[row_bytes + 1]
    cdef unsigned char *tmp
    cdef const unsigned char *src = &data[0]
    cdef float *dst = &out[0]
    cdef Py_ssize_t y, i, k, bad = -1
    cdef int ft
    cdef float top = 255.0 if depth == 8 else 65535.0
    if state.shape[0] < 2 * row_bytes + 2:
        raise ValueError("state must hold two rows")
    with nogil:
        for y in range(y0, y1):
            k = offset + y * (row_bytes + 1)
            ft = src[k]
            memcpy(cur, src + k + 1, row_bytes)
            if _unfilter_row(cur, prev, row_bytes, bpp, ft) < 0:
                bad = y
                break
            if depth == 8:
                for i in range(per):
                    dst[y * per + i] = <float>cur[i] / top
            else:
                for i in range(per):
                    dst[y * per + i] = <float>((cur[2 * i] << 8) | cur[2 * i + 1]) / top
            tmp = prev
            prev = cur
            cur = tmp
        if prev != &state[0]:
            memcpy(&state[0], prev, row_bytes)
    return bad


def up_filter_16(const unsigned short[:, ::1] rows, const unsigned short[::1] above,
                 unsigned char[:, ::1] out):
    """Rows of 16-bit samples as PNG rows with the Up filter: ``out[y] = 2, bytes - bytes above``.

    ``rows`` (n, m) native-endian samples, ``above`` the row before the first
    (zeros for the image's first row); ``out`` (n, 2 m + 1).  The samples are
    written big-endian, as PNG stores them.
    """
    cdef Py_ssize_t n = rows.shape[0], m = rows.shape[1], y, i
    cdef unsigned short v, p
    with nogil:
        for y in range(n):
            out[y, 0] = 2
            for i in range(m):
                v = rows[y, i]
                p = above[i] if y == 0 else rows[y - 1, i]
                out[y, 1 + 2 * i] = <unsigned char>((v >> 8) - (p >> 8))
                out[y, 2 + 2 * i] = <unsigned char>((v & 0xFF) - (p & 0xFF))


def up_filter_8(const unsigned char[:, ::1] rows, const unsigned char[::1] above,
                unsigned char[:, ::1] out):
    """Rows of 8-bit samples as PNG rows with the Up filter: ``out[y] = 2, bytes - bytes above``."""
    cdef Py_ssize_t n = rows.shape[0], m = rows.shape[1], y, i
    with nogil:
        for y in range(n):
            out[y, 0] = 2
            for i in range(m):
                out[y, 1 + i] = <unsigned char>(rows[y, i] - (above[i] if y == 0 else rows[y - 1, i]))



cdef extern from *:
    """
    /* Samples as levels of 0..top (top < 2^23): rint(clip(top * v, 0, top)), the float32
       product and round-half-to-even of :func:`holo2d.io.quantise`'s NumPy steps, one pass.
       Adding and taking away 2^23 rounds a float in [0, 2^23) to the nearest integer, ties
       to even, as rint does.  Returns 1 if a product is NaN or infinite (its level: 0). */
    #if defined(__GNUC__) && defined(__x86_64__) && !defined(__clang__)
    #define HOLO2D_LEVELS_ATTR __attribute__((target_clones("avx2", "default"), optimize("no-trapping-math")))
    #else
    #define HOLO2D_LEVELS_ATTR
    #endif
    #define HOLO2D_LEVELS(NAME, T)                                                       \
    HOLO2D_LEVELS_ATTR                                                                   \
    static int NAME(const float *restrict v, T *restrict out, Py_ssize_t n, float top)   \
    {                                                                                    \
        int bad = 0;                                                                     \
        for (Py_ssize_t i = 0; i < n; i++) {                                             \
            float s = v[i] * top;                                                        \
            const int finite = s - s == 0.0f;                                            \
            bad |= !finite;                                                              \
            s = finite ? s : 0.0f;                                                       \
            s = s < 0.0f ? 0.0f : s;                                                     \
            s = s > top ? top : s;                                                       \
            s = (s + 8388608.0f) - 8388608.0f;                                           \
            out[i] = (T)(int)s;                                                          \
        }                                                                                \
        return bad;                                                                      \
    }
    HOLO2D_LEVELS(holo2d_levels_8, unsigned char)
    HOLO2D_LEVELS(holo2d_levels_16, unsigned short)
    """
    int holo2d_levels_8(const float *v, unsigned char *out, Py_ssize_t n, float top) noexcept nogil
    int holo2d_levels_16(const float *v, unsigned short *out, Py_ssize_t n, float top) noexcept nogil


ctypedef fused level_t:
    unsigned char
    unsigned short


def quantise_float(const float[::1] values, level_t[::1] out, float top):
    """``out[i] = rint(clip(top * values[i], 0, top))`` in float32, one pass (``out``: uint8
    or uint16, as long as ``values``); 1 if a product is not finite, else 0
    (:func:`holo2d.io.quantise`)."""
    cdef Py_ssize_t n = values.shape[0]
    cdef int bad = 0
    if out.shape[0] != n:
        raise ValueError("values and out differ in length")
    if n == 0:
        return 0
    with nogil:
        if level_t is cython.uchar:
            bad = holo2d_levels_8(&values[0], &out[0], n, top)
        else:
            bad = holo2d_levels_16(&values[0], &out[0], n, top)
    return bad
