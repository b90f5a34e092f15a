/* circsim native helpers: small loops that numpy cannot vectorise, compiled once.
 *
 * slew_rows: the rig's slew limiter (circsim.rig.channels.Conditioner.process), the same
 * operations per sample and channel as the numpy loop there, for the rows whose targets
 * are all finite; it stops at the first row that is not, which Python handles. No I/O, no
 * allocation.
 */
#include <stdint.h>

typedef int64_t i64;

/* Rows m0 <= m < m1 of tgt (row-major, nch channels): y = clamp(last + clip(row - last,
 * -step, step)), unslewed channels take their target; y replaces the row and becomes last.
 * Returns the first row with ok[m] == 0, or m1. */
CS_EXPORT i64 slew_rows(i64 m0, i64 m1, i64 nch, double *tgt, const uint8_t *ok, double *last,
              const double *step, const double *lo, const double *hi,
              const uint8_t *unslewed) {
    for (i64 m = m0; m < m1; m++) {
        if (!ok[m]) return m;
        double *row = tgt + m * nch;
        for (i64 j = 0; j < nch; j++) {
            double d = row[j] - last[j];
            double ns = -step[j];
            d = d > ns ? d : ns;           /* np.maximum(d, -step) */
            d = d < step[j] ? d : step[j]; /* np.minimum(d, step) */
            d += last[j];
            if (unslewed[j]) d = row[j];
            d = d > lo[j] ? d : lo[j]; /* clamp again: an ulp can escape */
            d = d < hi[j] ? d : hi[j];
            row[j] = d;
            last[j] = d;
        }
    }
    return m1;
}
