/* circsim number text: float64 rows as CSV lines, each number as Python's repr(float).
 *
 * repr(float) is the shortest decimal that reads back to the same double (the closest of
 * those to the double, ties to an even last digit), spelled with an exponent from 1e16 up
 * and below 1e-4 ('1e+16', '1e-05', '0.0001', '5.0', '-0.0', 'inf', 'nan'). The digits come
 * from R. Giulietti's Schubfach method ("The Schubfach way to render doubles", 2020): the
 * double's rounding interval is scaled by 10^-k with one 128-bit multiply per bound
 * (round to odd), and the shortest candidate inside it is read off. The 617 scaled powers
 * of ten are computed exactly by the caller (circsim.results.floattext) and passed in, so
 * this file holds no table. No I/O, no allocation: the caller sizes the buffer
 * (CSV_CELL_MAX bytes a number, the prefix and the newline a row, CSV_SLACK at the end).
 */
#include <stdint.h>
#include <string.h>

typedef int64_t i64;
typedef uint64_t u64;
typedef int32_t i32;

#define CSV_CELL_MAX 25 /* '-' 17 digits '.' 'e-308', and the separator */
#define CSV_SLACK 32   /* bytes a number may write past its end (fixed-size copies) */
#define POW10_MIN (-292) /* first exponent of the table: g[0] for 10^-292 */

CS_EXPORT i64 csv_cell_max(void) { return CSV_CELL_MAX; }
CS_EXPORT i64 csv_slack(void) { return CSV_SLACK; }
CS_EXPORT i64 csv_pow10_min(void) { return POW10_MIN; }

/* floor(x / 2^n) for negative x too (arithmetic shift, as gcc and clang do) */
static inline i32 floor_shift(i32 x, int n) { return x >> n; }

/* (g * cp) >> 127, rounded to odd: g = hi:lo is the scaled power of ten, cp < 2^59. */
static inline u64 round_to_odd(u64 hi, u64 lo, u64 cp) {
#if defined(__SIZEOF_INT128__) && !defined(NUMFMT_NO_INT128)
    unsigned __int128 x = (unsigned __int128)cp * lo;
    unsigned __int128 y = (unsigned __int128)cp * hi + (u64)(x >> 64);
    return (u64)(y >> 63) | ((u64)y != 0);
#else
    /* 64x64 -> 128 by 32-bit halves, for compilers without __int128 */
    u64 a0 = cp & 0xffffffffu, a1 = cp >> 32;
    u64 b0 = lo & 0xffffffffu, b1 = lo >> 32;
    u64 m = a1 * b0 + ((a0 * b0) >> 32);
    u64 xh = a1 * b1 + (m >> 32) + (((m & 0xffffffffu) + a0 * b1) >> 32);
    b0 = hi & 0xffffffffu;
    b1 = hi >> 32;
    u64 p00 = a0 * b0, p01 = a0 * b1, p10 = a1 * b0, p11 = a1 * b1;
    u64 mid = p10 + (p00 >> 32) + (p01 & 0xffffffffu);
    u64 yl = (mid << 32) | (p00 & 0xffffffffu);
    u64 yh = p11 + (mid >> 32) + (p01 >> 32);
    yl += xh;
    yh += yl < xh;
    return ((yh << 1) | (yl >> 63)) | (yl != 0);
#endif
}

/* The shortest decimal digits * 10^exp of a finite v > 0 (digits may end in zeros). */
static inline void shortest(double v, const u64 *pow10, u64 *digits, i32 *exp10) {
    u64 bits;
    memcpy(&bits, &v, 8);
    u64 frac = bits & ((1ull << 52) - 1);
    i32 be = (i32)((bits >> 52) & 0x7ff);
    u64 c;
    i32 q;
    if (be != 0) {
        c = frac | (1ull << 52);
        q = be - 1075;
        if (q <= 0 && q > -53) { /* an integer below 2^53: itself */
            u64 f = c >> -q;
            if (f << -q == c) {
                *digits = f;
                *exp10 = 0;
                return;
            }
        }
    } else {
        c = frac;
        q = -1074;
    }
    int even = (c & 1) == 0;
    int closer_below = frac == 0 && be > 1; /* at a power of two the gap below is half */
    u64 cb = c << 2;
    u64 cbl = cb - 2 + (u64)closer_below, cbr = cb + 2;
    i32 k = floor_shift(q * 1262611 - (closer_below ? 524031 : 0), 22);
    i32 h = q + floor_shift(-k * 1741647, 19); /* q + floor(log2 10^-k), 0..3 */
    const u64 *g = pow10 + 2 * (-k - POW10_MIN);
    u64 vbl = round_to_odd(g[0], g[1], cbl << h);
    u64 vb = round_to_odd(g[0], g[1], cb << h);
    u64 vbr = round_to_odd(g[0], g[1], cbr << h);
    u64 lower = vbl + !even, upper = vbr - !even;
    u64 s = vb >> 2;
    if (s >= 10) { /* one digit fewer: at most one multiple of 10^(k+1) is inside */
        u64 sp = s / 10;
        int u_in = lower <= 40 * sp, w_in = 40 * sp + 40 <= upper;
        if (u_in != w_in) {
            *digits = sp + (u64)w_in;
            *exp10 = k + 1;
            return;
        }
    }
    int u_in = lower <= 4 * s, w_in = 4 * s + 4 <= upper;
    if (u_in != w_in) {
        *digits = s + (u64)w_in;
        *exp10 = k;
        return;
    }
    u64 mid = 4 * s + 2; /* both inside: the closer, ties to even */
    *digits = s + (u64)(vb > mid || (vb == mid && (s & 1)));
    *exp10 = k;
}

static const char DIG2[201] =
    "00010203040506070809101112131415161718192021222324252627282930313233343536373839"
    "40414243444546474849505152535455565758596061626364656667686970717273747576777879"
    "8081828384858687888990919293949596979899";

/* exactly 8 digits of v < 10^8 at p: two independent halves, two digits a lookup */
static inline void put8(char *p, uint32_t v) {
    uint32_t hi = v / 10000, lo = v % 10000;
    memcpy(p, DIG2 + 2 * (hi / 100), 2);
    memcpy(p + 2, DIG2 + 2 * (hi % 100), 2);
    memcpy(p + 4, DIG2 + 2 * (lo / 100), 2);
    memcpy(p + 6, DIG2 + 2 * (lo % 100), 2);
}

/* d < 10^17 as 17 digits with leading zeros at t[0..17) */
static inline void put17(char *t, u64 d) {
    u64 hi = d / 100000000;
    put8(t + 9, (uint32_t)(d - hi * 100000000));
    uint32_t top = (uint32_t)(hi / 100000000);
    put8(t + 1, (uint32_t)(hi - (u64)top * 100000000));
    t[0] = (char)('0' + top);
}

static const u64 POW10[20] = {1ull, 10ull, 100ull, 1000ull, 10000ull, 100000ull, 1000000ull,
    10000000ull, 100000000ull, 1000000000ull, 10000000000ull, 100000000000ull,
    1000000000000ull, 10000000000000ull, 100000000000000ull, 1000000000000000ull,
    10000000000000000ull, 100000000000000000ull, 1000000000000000000ull,
    10000000000000000000ull};

/* the number of decimal digits of 0 < d < 10^19 */
static inline int ndigits(u64 d) {
#if defined(__GNUC__) || defined(__clang__)
    int t = ((64 - __builtin_clzll(d)) * 1233) >> 12; /* about log10(2^bits) */
    return t + (d >= POW10[t]);
#else
    int n = 1;
    while (n < 19 && d >= POW10[n]) n++;
    return n;
#endif
}

/* 16 bytes from s to d (the row buffer has CSV_SLACK bytes to spare for the overshoot) */
static inline void copy16(char *d, const char *s) { memcpy(d, s, 16); }

/* repr(v) into out; returns the length. May write up to CSV_SLACK bytes past it. */
static inline int repr_double(double v, const u64 *pow10, char *out) {
    u64 bits;
    memcpy(&bits, &v, 8);
    char *p = out;
    if (((bits >> 52) & 0x7ff) == 0x7ff) {
        if (bits & ((1ull << 52) - 1)) { /* every NaN is 'nan', whatever its sign */
            memcpy(p, "nan", 3);
            return 3;
        }
        if (bits >> 63) *p++ = '-';
        memcpy(p, "inf", 3);
        return (int)(p - out) + 3;
    }
    if (bits >> 63) {
        *p++ = '-';
        v = -v;
    }
    if (v == 0.0) {
        memcpy(p, "0.0", 3);
        return (int)(p - out) + 3;
    }
    u64 d;
    i32 e;
    shortest(v, pow10, &d, &e);
    /* repr shows no trailing zeros: 8 at a time, then 4, 2, 1 (short decimals have many) */
    while (d % 100000000 == 0) {
        d /= 100000000;
        e += 8;
    }
    if (d % 10000 == 0) {
        d /= 10000;
        e += 4;
    }
    if (d % 100 == 0) {
        d /= 100;
        e += 2;
    }
    if (d % 10 == 0) {
        d /= 10;
        e++;
    }
    int n = ndigits(d);
    int decpt = n + e; /* value = 0.DIGITS * 10^decpt */
    char t[40];
    put17(t, d);
    const char *dg = t + 17 - n; /* the n digits */
    if (decpt > 16 || decpt <= -4) {
        /* d[.ddd]e±XX, at least two exponent digits */
        p[0] = dg[0];
        if (n > 1) {
            p[1] = '.';
            copy16(p + 2, dg + 1);
            p += n + 1;
        } else {
            p += 1;
        }
        int x = decpt - 1;
        p[0] = 'e';
        p[1] = x < 0 ? '-' : '+';
        p += 2;
        if (x < 0) x = -x;
        if (x >= 100) {
            *p++ = (char)('0' + x / 100);
            x %= 100;
        }
        memcpy(p, DIG2 + 2 * x, 2);
        p += 2;
    } else if (decpt <= 0) { /* 0.000ddd: decpt is -3..0 */
        memcpy(p, "0.000", 5);
        p += 2 - decpt;
        copy16(p, dg);
        if (n > 16) p[16] = dg[16];
        p += n;
    } else if (decpt < n) { /* ddd.ddd */
        copy16(p, dg);
        p[decpt] = '.';
        copy16(p + decpt + 1, dg + decpt);
        p += n + 1;
    } else { /* ddd000.0: n <= decpt <= 16 */
        copy16(p, dg);
        memcpy(p + n, "0000000000000000", 16);
        memcpy(p + decpt, ".0", 2);
        p += decpt + 2;
    }
    return (int)(p - out);
}

/* Rows [r0, r1) of data (row-major, ncols float64 each) as CSV lines into out:
 * prefix, then the numbers joined by ',', then '\n'. Returns the bytes written; out must
 * hold (r1 - r0) * (plen + 1 + ncols * CSV_CELL_MAX) + CSV_SLACK. */
CS_EXPORT i64 csv_rows(const double *data, i64 r0, i64 r1, i64 ncols, const char *prefix, i64 plen,
             const u64 *pow10, char *out) {
    char *p = out;
    for (i64 r = r0; r < r1; r++) {
        const double *row = data + r * ncols;
        if (plen) {
            memcpy(p, prefix, (size_t)plen);
            p += plen;
        }
        for (i64 j = 0; j < ncols; j++) {
            p += repr_double(row[j], pow10, p);
            *p++ = ',';
        }
        if (ncols) p--;
        *p++ = '\n';
    }
    return (i64)(p - out);
}
