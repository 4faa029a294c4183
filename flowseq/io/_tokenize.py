"""The numba kernels of the text tokenizer: correctly rounded decimal numbers, lines cut into columns.

:func:`parse_rows` parses whole lines of a byte buffer into a batch of
float64 rows (the driver, :mod:`flowseq.io._parse`, cuts a file into such
buffers); :func:`parse_numbers` applies the same kernel to a short string.
Numbers are parsed correctly rounded, equal to Python's ``float(token)``:

* Clinger's fast path — at most 2**53 for the decimal mantissa and a power of
  ten of at most 22 — is one exact multiplication or division [1]_; it covers
  ``%.6e``, ``%g`` and other exports with up to 15 significant digits.
* Otherwise the Eisel–Lemire algorithm with a 128-bit table of powers of ten
  [2]_ [3]_ handles mantissas of up to 19 digits (``%.17g``, ``repr``) and, for
  longer ones, the 19-digit truncation when both of its neighbours agree.
* The rare rest (subnormal results, overflow, exact halfway ambiguities) is
  collected per batch (the *slow* tokens) and parsed by numpy's
  string-to-float conversion (:func:`convert_slow`).

A token is a plain decimal number: an optional sign, digits with an optional
decimal point, an optional exponent (``e`` or ``E``).  Anything else —
including ``nan`` and ``inf``, which ``float`` would accept — is reported
with one of the line error codes ``ERR_*``.

References
----------
.. [1] W. D. Clinger, "How to read floating point numbers accurately",
   PLDI 1990, doi:10.1145/93542.93557.
.. [2] D. Lemire, "Number parsing at a gigabyte per second", Software:
   Practice and Experience 51 (2021) 1700-1727, doi:10.1002/spe.2984.
.. [3] N. Tao, "The Eisel-Lemire ParseNumberF64 Algorithm" (2020),
   https://nigeltao.github.io/blog/2020/eisel-lemire.html
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..kernels._cache import install

install()  # flowseq's cache folders, before the first kernel here is defined

__all__ = [
    "ERR_NONE",
    "ERR_NCOLS",
    "ERR_TOKEN",
    "ERR_EMPTY",
    "ERR_OVERFLOW",
    "byte_classes",
    "parse_rows",
    "convert_slow",
    "parse_numbers",
]

# -- tables -------------------------------------------------------------------

_MIN_EXP10 = -348
_MAX_EXP10 = 347


def _power_of_ten_table() -> tuple[np.ndarray, np.ndarray]:
    """128-bit mantissas of 10**q, q = -348..347, rounded down (hi, lo words)."""
    hi = np.empty(_MAX_EXP10 - _MIN_EXP10 + 1, dtype=np.uint64)
    lo = np.empty_like(hi)
    mask = (1 << 64) - 1
    for i, q in enumerate(range(_MIN_EXP10, _MAX_EXP10 + 1)):
        if q >= 0:
            v = 10**q
            bl = v.bit_length()
            m = v >> (bl - 128) if bl > 128 else v << (128 - bl)
        else:
            d = 10**-q
            m = (1 << (d.bit_length() + 127)) // d
        hi[i] = m >> 64
        lo[i] = m & mask
    return hi, lo


_POW10_HI, _POW10_LO = _power_of_ten_table()
#: exact doubles 1e0 .. 1e22
_EXACT_POW10 = np.array([10.0**k for k in range(23)])
#: for exponents e = -22..22 at index e + 22: multiply by _POW10_MUL, divide by _POW10_DIV (one is 1)
_POW10_MUL = np.array([1.0] * 22 + [10.0**k for k in range(23)])
_POW10_DIV = np.array([10.0**k for k in range(22, 0, -1)] + [1.0] * 23)

_U0 = np.uint64(0)
_U1 = np.uint64(1)
_U2 = np.uint64(2)
_U3 = np.uint64(3)
_U4 = np.uint64(4)
_U8 = np.uint64(8)
_U9 = np.uint64(9)
_U10 = np.uint64(10)
_U16 = np.uint64(16)
_U32 = np.uint64(32)
_U48 = np.uint64(48)
_U53 = np.uint64(53)
_U56 = np.uint64(56)
_U60 = np.uint64(60)
_U62 = np.uint64(62)
_U63 = np.uint64(63)
_M32 = np.uint64(0xFFFFFFFF)
_M1FF = np.uint64(0x1FF)
_TWO53 = np.uint64(1 << 53)
_ALL1 = np.uint64(0xFFFFFFFFFFFFFFFF)

# status of a parsed token
_OK, _SLOW, _BAD = 0, 1, 2
# error codes of a line
ERR_NONE, ERR_NCOLS, ERR_TOKEN, ERR_EMPTY, ERR_OVERFLOW = 0, 1, 2, 3, 4

# -- number parsing kernels ----------------------------------------------------


@njit(cache=True, nogil=True, forceinline=True)
def _clz64(x):
    """Leading zero bits of a non-zero uint64."""
    n = 0
    if (x >> _U32) == _U0:
        n += 32
        x = x << _U32
    if (x >> _U48) == _U0:
        n += 16
        x = x << _U16
    if (x >> _U56) == _U0:
        n += 8
        x = x << _U8
    if (x >> _U60) == _U0:
        n += 4
        x = x << _U4
    if (x >> _U62) == _U0:
        n += 2
        x = x << _U2
    if (x >> _U63) == _U0:
        n += 1
    return n


@njit(cache=True, nogil=True, forceinline=True)
def _mul64(a, b):
    """Full 128-bit product of two uint64: (hi, lo)."""
    a_lo = a & _M32
    a_hi = a >> _U32
    b_lo = b & _M32
    b_hi = b >> _U32
    p0 = a_lo * b_lo
    p1 = a_lo * b_hi
    p2 = a_hi * b_lo
    p3 = a_hi * b_hi
    mid = (p0 >> _U32) + (p1 & _M32) + (p2 & _M32)
    lo = (p0 & _M32) | (mid << _U32)
    hi = p3 + (p1 >> _U32) + (p2 >> _U32) + (mid >> _U32)
    return hi, lo


@njit(cache=True, nogil=True, forceinline=True)
def _eisel_lemire(man, exp10, tab_hi, tab_lo):
    """``man * 10**exp10`` correctly rounded, or ok=False when undecided (man != 0)."""
    if exp10 < _MIN_EXP10 or exp10 > _MAX_EXP10:
        return 0.0, False
    clz = _clz64(man)
    man = man << np.uint64(clz)
    ret_exp2 = ((217706 * exp10) >> 16) + 64 + 1023 - clz
    idx = exp10 - _MIN_EXP10
    x_hi, x_lo = _mul64(man, tab_hi[idx])
    if (x_hi & _M1FF) == _M1FF and (x_lo + man) < man:
        y_hi, y_lo = _mul64(man, tab_lo[idx])
        m_hi = x_hi
        m_lo = x_lo + y_hi
        if m_lo < x_lo:
            m_hi += _U1
        if (m_hi & _M1FF) == _M1FF and m_lo == _ALL1 and (y_lo + man) < man:
            return 0.0, False
        x_hi = m_hi
        x_lo = m_lo
    msb = x_hi >> _U63
    mant = x_hi >> (msb + _U9)
    ret_exp2 -= 1 - np.int64(msb)
    if x_lo == _U0 and (x_hi & _M1FF) == _U0 and (mant & _U3) == _U1:
        return 0.0, False
    mant += mant & _U1
    mant = mant >> _U1
    if (mant >> _U53) > _U0:
        mant = mant >> _U1
        ret_exp2 += 1
    if ret_exp2 <= 0 or ret_exp2 >= 0x7FF:
        return 0.0, False
    return math.ldexp(float(mant), ret_exp2 - 1075), True


@njit(cache=True, nogil=True)
def _parse_number(buf, pos, end, pow10, tab_hi, tab_lo):
    """Parse the number at ``buf[pos]``: (value, status, position after it).

    Status ``_OK``, ``_SLOW`` (valid syntax, value needs ``float()``) or
    ``_BAD`` (not a number).  The caller checks what follows the number.
    """
    neg = False
    c = buf[pos]
    if c == 45:  # '-'
        neg = True
        pos += 1
    elif c == 43:  # '+'
        pos += 1
    w = _U0
    nd = 0  # significant digits kept in w
    ndigits = 0  # all digits seen
    exp10 = 0
    trunc = False
    while pos < end:
        d = np.int64(buf[pos]) - 48
        if d < 0 or d > 9:
            break
        ndigits += 1
        if nd < 19:
            if nd > 0 or d != 0:
                w = w * _U10 + np.uint64(d)
                nd += 1
        else:
            exp10 += 1
            if d != 0:
                trunc = True
        pos += 1
    if pos < end and buf[pos] == 46:  # '.'
        pos += 1
        while pos < end:
            d = np.int64(buf[pos]) - 48
            if d < 0 or d > 9:
                break
            ndigits += 1
            if nd < 19:
                if nd > 0 or d != 0:
                    w = w * _U10 + np.uint64(d)
                    nd += 1
                exp10 -= 1
            elif d != 0:
                trunc = True
            pos += 1
    if ndigits == 0:
        return 0.0, _BAD, pos
    if pos < end and (buf[pos] == 101 or buf[pos] == 69):  # 'e' 'E'
        pos += 1
        eneg = False
        if pos < end and (buf[pos] == 45 or buf[pos] == 43):
            eneg = buf[pos] == 45
            pos += 1
        e = 0
        edigits = 0
        while pos < end:
            d = np.int64(buf[pos]) - 48
            if d < 0 or d > 9:
                break
            if e < 100000:
                e = e * 10 + d
            edigits += 1
            pos += 1
        if edigits == 0:
            return 0.0, _BAD, pos
        exp10 += -e if eneg else e
    if w == _U0:
        return (-0.0 if neg else 0.0), _OK, pos
    status = _OK
    v = 0.0
    if not trunc:
        if w <= _TWO53 and -22 <= exp10 <= 22:
            fw = float(w)
            v = fw * pow10[exp10] if exp10 >= 0 else fw / pow10[-exp10]
        else:
            v, ok = _eisel_lemire(w, exp10, tab_hi, tab_lo)
            if not ok:
                status = _SLOW
    else:
        v, ok = _eisel_lemire(w, exp10, tab_hi, tab_lo)
        v2, ok2 = _eisel_lemire(w + _U1, exp10, tab_hi, tab_lo)
        if not (ok and ok2 and v == v2):
            status = _SLOW
    return (-v if neg else v), status, pos


# byte classes for the tokenizer
_C_OTHER, _C_SPACE, _C_NEWLINE, _C_DELIM = 0, 1, 2, 3


def byte_classes(delimiter: str | None) -> np.ndarray:
    """The 256-entry class table of the tokenizer for a separator (None: whitespace)."""
    cls = np.zeros(256, dtype=np.uint8)
    for c in b" \t\r\v\f":
        cls[c] = _C_SPACE
    cls[10] = _C_NEWLINE
    if delimiter is not None:
        cls[ord(delimiter)] = _C_DELIM
    return cls


@njit(cache=True, nogil=True)
def _parse_rows(buf, pos, end, cls, separated, colmap, vals, lines, line_no, slow, pow10, tab_hi, tab_lo):
    """Parse whole lines of ``buf[pos:end]`` into ``vals``.

    ``buf[end - 1]`` must be a newline (every line ends with one: the reader
    appends one after the last line of a file).  ``cls`` is the byte class
    table (:func:`byte_classes`); ``separated`` is true when columns are
    split by a separator byte (CSV) rather than by whitespace.  ``colmap[j]``
    is the batch column of token ``j`` of a line, or -1 to skip it; a line
    must have ``len(colmap)`` tokens.  Stops at ``end``, when ``vals`` is
    full, when ``slow`` may overflow, or at the first bad line.

    Returns ``(pos, nrows, nslow, line_no, err, err_line, err_a, err_b, err_tok)``.
    """
    ntok = colmap.shape[0]
    maxrows = vals.shape[0]
    maxslow = slow.shape[0]
    pow_mul = _POW10_MUL
    pow_div = _POW10_DIV
    u10 = _U10
    u48 = _U48
    row = 0
    nslow = 0
    while pos < end:
        if row >= maxrows or nslow + ntok > maxslow:
            break
        tok = 0
        while True:
            # inside a line no bound check is needed: the line ends with a newline
            while cls[buf[pos]] == _C_SPACE:
                pos += 1
            k = cls[buf[pos]]
            if k == _C_NEWLINE:
                break
            if k == _C_DELIM:
                return pos, row, nslow, line_no, ERR_EMPTY, line_no, pos, pos, tok
            start = pos
            col = colmap[tok] if tok < ntok else -1
            if col >= 0:
                # branch-free sign: signs are random in CFD data, a branch would mispredict
                c = buf[pos]
                neg = c == 45
                pos += np.int64(neg) | np.int64(c == 43)
                w = _U0
                s0 = pos
                while True:
                    d = np.uint64(buf[pos]) - u48
                    if d >= u10:
                        break
                    w = w * u10 + d
                    pos += 1
                nd = pos - s0
                e = 0
                if buf[pos] == 46:  # '.'
                    pos += 1
                    s1 = pos
                    while True:
                        d = np.uint64(buf[pos]) - u48
                        if d >= u10:
                            break
                        w = w * u10 + d
                        pos += 1
                    nd += pos - s1
                    e = s1 - pos
                ok = nd > 0
                if ok and (buf[pos] | 32) == 101:  # 'e' or 'E'
                    pos += 1
                    c = buf[pos]
                    eneg = c == 45
                    pos += np.int64(eneg) | np.int64(c == 43)
                    x = 0
                    s2 = pos
                    while True:
                        d = np.uint64(buf[pos]) - u48
                        if d >= u10:
                            break
                        if x < 100000:
                            x = x * 10 + np.int64(d)
                        pos += 1
                    if pos == s2:
                        ok = False
                    e += -x if eneg else x
                if not ok or cls[buf[pos]] == _C_OTHER:
                    q = start
                    while cls[buf[q]] == _C_OTHER:
                        q += 1
                    return pos, row, nslow, line_no, ERR_TOKEN, line_no, start, q, tok
                status = _OK
                if nd <= 19:
                    if w <= _TWO53 and -22 <= e <= 22:
                        v = float(w)
                        # one of the two is 1 (exact), so the result is one correctly rounded operation
                        v = v * pow_mul[e + 22] / pow_div[e + 22]
                    elif w == _U0:
                        v = 0.0
                    else:
                        v, good = _eisel_lemire(w, e, tab_hi, tab_lo)
                        if not good:
                            status = _SLOW
                    v = -v if neg else v
                else:
                    v, status, _ = _parse_number(buf, start, pos, pow10, tab_hi, tab_lo)
                if status == _SLOW:
                    slow[nslow, 0] = row
                    slow[nslow, 1] = col
                    slow[nslow, 2] = start
                    slow[nslow, 3] = pos
                    nslow += 1
                vals[row, col] = v
            elif separated:
                while cls[buf[pos]] == _C_OTHER or cls[buf[pos]] == _C_SPACE:
                    pos += 1
            else:
                while cls[buf[pos]] == _C_OTHER:
                    pos += 1
            tok += 1
            if separated:
                # after a value only spaces, then a separator or the end of the line
                while cls[buf[pos]] == _C_SPACE:
                    pos += 1
                k = cls[buf[pos]]
                if k == _C_OTHER:
                    q = pos
                    while cls[buf[q]] != _C_NEWLINE and cls[buf[q]] != _C_DELIM:
                        q += 1
                    while q > start and cls[buf[q - 1]] == _C_SPACE:
                        q -= 1
                    return pos, row, nslow, line_no, ERR_TOKEN, line_no, start, q, tok - 1
                if k == _C_DELIM:
                    pos += 1
                    q = pos
                    while cls[buf[q]] == _C_SPACE:
                        q += 1
                    if cls[buf[q]] == _C_NEWLINE:
                        # one trailing separator at the end of a line is allowed
                        pos = q
                        if tok != ntok:
                            return pos, row, nslow, line_no, ERR_EMPTY, line_no, q, q, tok
                        break
        if tok != 0:
            if tok != ntok:
                return pos, row, nslow, line_no, ERR_NCOLS, line_no, 0, 0, tok
            lines[row] = line_no
            row += 1
        pos += 1  # the newline
        line_no += 1
    return pos, row, nslow, line_no, ERR_NONE, 0, 0, 0, 0


_WS_CLASSES = byte_classes(None)


@njit(cache=True, nogil=True)
def _gather_tokens(buf, slow, nslow, width):
    out = np.zeros((nslow, width), dtype=np.uint8)
    for i in range(nslow):
        a = slow[i, 2]
        b = slow[i, 3]
        for k in range(b - a):
            out[i, k] = buf[a + k]
    return out


def parse_rows(
    buf: np.ndarray,
    pos: int,
    end: int,
    cls: np.ndarray,
    separated: bool,
    colmap: np.ndarray,
    vals: np.ndarray,
    lines: np.ndarray,
    line_no: int,
    slow: np.ndarray,
) -> tuple[int, int, int, int, int, int, int, int, int]:
    """:func:`_parse_rows` with the tables of powers of ten; see it for the arguments and the result."""
    return _parse_rows(
        buf, pos, end, cls, separated, colmap, vals, lines, line_no, slow, _EXACT_POW10, _POW10_HI, _POW10_LO
    )  # fmt: skip


def convert_slow(buf: np.ndarray, slow: np.ndarray) -> np.ndarray:
    """The tokens the kernel left undecided, parsed by numpy's string-to-float conversion."""
    width = int((slow[:, 3] - slow[:, 2]).max())
    toks = _gather_tokens(buf, slow, slow.shape[0], width)
    return toks.view(f"S{width}").ravel().astype(np.float64)


def parse_numbers(text: str | bytes) -> np.ndarray:
    """Whitespace-separated decimal numbers of ``text`` as float64, each equal to ``float(token)``.

    Uses the same kernel as the file readers (one token per line); meant for
    short strings and tests.  Raises ``ValueError`` on a token that is not a
    plain decimal number or whose value is not finite.
    """
    data = text.encode() if isinstance(text, str) else bytes(text)
    toks = data.split()
    n = len(toks)
    if n == 0:
        return np.empty(0)
    buf = np.frombuffer(bytearray(b"\n".join(toks) + b"\n"), dtype=np.uint8)
    vals = np.empty((n, 1))
    lines = np.empty(n, dtype=np.int64)
    slow = np.empty((n + 1, 4), dtype=np.int64)
    _, nrows, nslow, _, err, eline, _, _, _ = parse_rows(
        buf, 0, buf.size, _WS_CLASSES, False, np.zeros(1, dtype=np.int64), vals, lines, 1, slow
    )  # fmt: skip
    if err != ERR_NONE:
        raise ValueError(f"{toks[eline - 1].decode(errors='replace')!r} is not a plain decimal number")
    if nslow:
        vals[slow[:nslow, 0], 0] = convert_slow(buf, slow[:nslow])
    out = vals[:, 0]
    if not np.all(np.isfinite(out)):
        i = int(np.flatnonzero(~np.isfinite(out))[0])
        raise ValueError(f"{toks[i].decode()!r} is not finite")
    return out
