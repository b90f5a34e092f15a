/* circsim compiled kernel: sparse LU with a fixed pattern and a fixed (static) pivot order.
 *
 * For the kernel's large circuits (n >= the sparse threshold). circsim/fast/sparse.py
 * (make_plan) chooses the row and column permutations on sample values and computes the
 * fill pattern; everything is flattened into one int64 "plan". Here only numbers move:
 * sp_factor refactors the Jacobian (CSC data in Layout's pattern order) with the plan's
 * pivot order, left-looking column by column (Gilbert-Peierls without the symbolic part),
 * and refuses (-1) when a value is not finite, or a pivot is zero, cancelled, tiny against
 * the entries under it or off a diagonal that has grown (an order gone bad for the current
 * values: the tests at SP_SINGULAR_RATIO below),
 * so the caller can ask Python for a new plan on the current values (and reports a singular
 * matrix when the new plan refuses too); sp_solve does the two
 * triangular solves. No pivot search, no allocation, no I/O: every array is the caller's.
 *
 * Plan (int64), header then sections, each section at the offset the header gives:
 *   [0] SP_MAGIC  [1] n  [2] nnz_a (entries of a)  [3] nnz_lu (entries of the factor)
 *   [4] lu_len = nnz_lu + 2n (the length of the lu array)
 *   [5] cp     n+1  column j of L+U is lu[cp[j] .. cp[j+1]): U rows ascending, then the
 *                   diagonal (at dp[j]), then L rows (unit diagonal not stored)
 *   [6] dp     n    position of column j's diagonal
 *   [7] ri     nnz_lu  permuted row of each factor entry
 *   [8] acol   n    original column of permuted column j
 *   [9] aptr   n+1  the CSC column pointers of a (Layout.csc_indptr)
 *   [10] arow  nnz_a  permuted row of each entry of a
 *   [11] pr    n    permuted position of original row r
 *   [12] pc    n    permuted position of original column c
 *   [13] the largest |U[k, m] / U[k, k]| the plan accepts (SP_ROW_GROWTH below)
 * lu: [0, nnz_lu) the factor, [nnz_lu, nnz_lu + n) the reciprocal pivots, then n doubles of
 * scratch for sp_factor.
 * sp_valid checks a plan read from a file before it is used (circsim/fast/plans.py).
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#ifndef CS_I64
#define CS_I64
typedef int64_t i64;
#endif

#define SP_MAGIC 0x53504c5502LL /* "SPLU", version 2 (1 had no row-growth bound) */
#define SP_HEADER 16
/* Refusals. An MNA matrix at a small step mixes rows of very different scales (C/h ~ 4e14
 * in a node's row beside the ±1 of a source's or a valve's), so the tests that choose
 * between rows compare entries scaled by their row's largest entry of A (as make_plan
 * orders on row-equilibrated values); unscaled, threshold pivoting happily pivots a
 * branch current on a big node row (entry 1 against the row's 4e14), and the current then
 * comes out as that row's rounding (3e-2 mL/s measured on seed_model at a 4e-14 s step,
 * against 2e-13 through the dense LU).
 * - a pivot below SP_SINGULAR_RATIO times its own entry of A is cancellation (the matrix
 *   is singular to working precision). Not against the column's U entries: those are
 *   other rows', of other scales.
 * - a scaled pivot below SP_GROWTH_RATIO times the largest scaled entry under it: the
 *   static order no longer suits the values (threshold pivoting on the column).
 * - a pivot off the diagonal while the column's diagonal candidate (row c for column c of
 *   A, the entry SuperLU prefers at threshold 0.1) is, scaled, at least SP_DIAG_RATIO
 *   times it: the order was made where that diagonal was small, and now it is not (a
 *   valve that shut: its branch row is its current's natural pivot, which alone gives the
 *   current as an exact 0). The gap between 0.1 and SP_DIAG_RATIO keeps values near the
 *   threshold from flipping orders step after step.
 * A fresh plan (SuperLU at threshold 0.1 on these values) passes all three. */
/* SP_ROW_GROWTH: an entry of U's row k larger than plan[13] times its pivot U[k, k]. The
 * back substitution x_k = (y_k - sum U[k, m] x_m) / U[k, k] multiplies the rounding of
 * every x_m by that ratio, and partial pivoting (which bounds L, not U) does not bound it.
 * A static order that pivots a singleton column early (minimum degree's first choice: a 0 V
 * sense source's current, whose only entry is in a node's row) leaves that row's C/h and
 * control couplings in U: seed_model's ventricle at a 2e-14 s step had U[k, m] / U[k, k] =
 * 1.7e15, its sense current came out as 3.6e-6 mL/s of rounding, and Newton failed; the
 * natural order had 30. make_plan measures the ratio on its sample, prefers orders where it
 * is small, and writes the bound: 10 times the sample's ratio, at least 1e3, so a fresh plan
 * passes and a plan refuses when the step's scale has grown its ratio tenfold. */
#define SP_SINGULAR_RATIO 1e-13
#define SP_GROWTH_RATIO 1e-6
#define SP_DIAG_RATIO 0.5

static int sp_factor(const i64 *plan, const double *a, double *lu) {
    if (plan[0] != SP_MAGIC) return -1;
    const i64 n = plan[1], nnz = plan[3];
    const i64 *cp = plan + plan[5], *dp = plan + plan[6], *ri = plan + plan[7];
    const i64 *acol = plan + plan[8], *aptr = plan + plan[9], *arow = plan + plan[10];
    const i64 *pr = plan + plan[11];
    const double row_growth = (double)plan[13];
    double *inv = lu + nnz, *x = lu + nnz + n;
    /* x is all zeros between columns: each column's gather clears what it touched */
    memset(x, 0, sizeof(double) * (size_t)n);
    /* inv[i] holds 1 / (row i's largest |entry| of A) until column i writes its pivot's
     * reciprocal there: column j reads the scales of rows j and under only */
    memset(inv, 0, sizeof(double) * (size_t)n);
    for (i64 e = 0; e < plan[2]; e++) {
        const double v = fabs(a[e]);
        if (v > inv[arow[e]]) inv[arow[e]] = v;
    }
    for (i64 i = 0; i < n; i++) inv[i] = 1.0 / inv[i]; /* a zero row: inf, its pivot is 0 */
    for (i64 j = 0; j < n; j++) {
        const i64 c = acol[j], d = dp[j], end = cp[j + 1];
        for (i64 e = aptr[c]; e < aptr[c + 1]; e++) x[arow[e]] = a[e];
        const double own = fabs(x[j]); /* the pivot's entry of A, before the updates */
        const i64 diag = pr[c];        /* where row c (column c's diagonal) went */
        double below = 0.0;            /* largest scaled |entry| of L's part */
        double grow = 0.0;             /* largest |U[k, j] / U[k, k]| */
        int nan = 0;                   /* a NaN anywhere refuses the column */
        /* U part in ascending row order: a valid topological order of L's graph */
        for (i64 p = cp[j]; p < d; p++) {
            const i64 k = ri[p];
            const double xk = x[k];
            lu[p] = xk;
            x[k] = 0.0;
            nan |= xk != xk;
            if (xk == 0.0) continue;
            const double g = fabs(xk * inv[k]); /* inv[k] = 1 / U[k, k]: row k is done */
            if (g > grow) grow = g;
            for (i64 q = dp[k] + 1; q < cp[k + 1]; q++) x[ri[q]] -= lu[q] * xk;
        }
        const double piv = x[j], apiv = fabs(piv), spiv = apiv * inv[j];
        /* 0 unless the diagonal candidate is under the pivot (x is 0 off the pattern) */
        const double cand = diag > j ? fabs(x[diag]) * inv[diag] : 0.0;
        x[j] = 0.0;
        for (i64 p = d + 1; p < end; p++) { /* gathered unscaled, divided below */
            const i64 i = ri[p];
            const double v = x[i], sv = fabs(v) * inv[i];
            lu[p] = v;
            x[i] = 0.0;
            if (sv > below) below = sv;
            nan |= v != v;
        }
        if (nan || !isfinite(piv) || piv == 0.0 || apiv < SP_SINGULAR_RATIO * own ||
            spiv < SP_GROWTH_RATIO * below || cand >= SP_DIAG_RATIO * spiv || grow > row_growth)
            return -1;
        /* divide rather than multiply by 1/piv: the division is on the critical path of a
         * chain of columns, the reciprocal (for sp_solve) is not */
        lu[d] = piv;
        for (i64 p = d + 1; p < end; p++) lu[p] /= piv;
        inv[j] = 1.0 / piv;
    }
    return 0;
}

static void sp_solve(const i64 *plan, const double *lu, double *b, double *work) {
    const i64 n = plan[1], nnz = plan[3];
    const i64 *cp = plan + plan[5], *dp = plan + plan[6], *ri = plan + plan[7];
    const i64 *pr = plan + plan[11], *pc = plan + plan[12];
    const double *inv = lu + nnz;
    double *w = work;
    for (i64 r = 0; r < n; r++) w[pr[r]] = b[r];
    for (i64 k = 0; k < n; k++) { /* L y = P b, unit diagonal, by columns */
        const double yk = w[k];
        if (yk == 0.0) continue;
        for (i64 q = dp[k] + 1; q < cp[k + 1]; q++) w[ri[q]] -= lu[q] * yk;
    }
    for (i64 k = n - 1; k >= 0; k--) { /* U z = y, by columns */
        const double zk = w[k] * inv[k];
        w[k] = zk;
        if (zk == 0.0) continue;
        for (i64 q = cp[k]; q < dp[k]; q++) w[ri[q]] -= lu[q] * zk;
    }
    for (i64 c = 0; c < n; c++) b[c] = w[pc[c]];
}

/* Whether plan (len words) is one that sp_factor and sp_solve can run on the n×n CSC
 * pattern (aptr, rows: Layout's indptr and rows) without reading or writing out of bounds
 * and without leaving out a fill entry (which would give a wrong factor, not a refusal):
 * the header and sections as make_plan writes them, permutations that agree with each
 * other and with the pattern, every column of L+U strictly ascending with its diagonal
 * where dp says, and the pattern closed under the elimination (column j holds its entries
 * of A and, for each k in its U part, every row of L's column k). 1 valid, 0 not; work: n
 * i64 of scratch. Cost: one pass over the plan and one over the elimination's updates. */
static int sp_valid(const i64 *plan, i64 len, i64 n, const i64 *aptr, const i64 *rows,
                    i64 *work) {
    if (n < 1 || len < SP_HEADER || plan[0] != SP_MAGIC || plan[1] != n) return 0;
    const i64 nnz_a = aptr[n], nnz = plan[3];
    if (plan[2] != nnz_a || nnz < n || nnz > n * n || plan[4] != nnz + 2 * n || plan[13] < 1)
        return 0;
    const i64 sizes[8] = {n + 1, n, nnz, n, n + 1, nnz_a, n, n};
    i64 off = SP_HEADER;
    for (int s = 0; s < 8; s++) {
        if (plan[5 + s] != off) return 0;
        off += sizes[s];
    }
    if (off != len) return 0;
    const i64 *cp = plan + plan[5], *dp = plan + plan[6], *ri = plan + plan[7];
    const i64 *acol = plan + plan[8], *paptr = plan + plan[9], *arow = plan + plan[10];
    const i64 *pr = plan + plan[11], *pc = plan + plan[12];
    i64 *mark = work;
    for (i64 j = 0; j <= n; j++)
        if (paptr[j] != aptr[j]) return 0;
    const i64 *perms[2] = {pr, pc};
    for (int s = 0; s < 2; s++) { /* pr and pc are permutations */
        for (i64 i = 0; i < n; i++) mark[i] = 0;
        for (i64 i = 0; i < n; i++) {
            const i64 v = perms[s][i];
            if (v < 0 || v >= n || mark[v]) return 0;
            mark[v] = 1;
        }
    }
    for (i64 c = 0; c < n; c++)
        if (acol[pc[c]] != c) return 0;
    for (i64 e = 0; e < nnz_a; e++)
        if (rows[e] < 0 || rows[e] >= n || arow[e] != pr[rows[e]]) return 0;
    if (cp[0] != 0 || cp[n] != nnz) return 0;
    for (i64 j = 0; j < n; j++) {
        if (cp[j + 1] <= cp[j] || dp[j] < cp[j] || dp[j] >= cp[j + 1] || ri[dp[j]] != j) return 0;
        for (i64 p = cp[j]; p < cp[j + 1]; p++)
            if (ri[p] < 0 || ri[p] >= n || (p > cp[j] && ri[p] <= ri[p - 1])) return 0;
    }
    for (i64 i = 0; i < n; i++) mark[i] = -1;
    for (i64 j = 0; j < n; j++) { /* closure; mark[i] == j: row i is in column j */
        for (i64 p = cp[j]; p < cp[j + 1]; p++) mark[ri[p]] = j;
        const i64 c = acol[j];
        for (i64 e = aptr[c]; e < aptr[c + 1]; e++)
            if (mark[arow[e]] != j) return 0;
        for (i64 p = cp[j]; p < dp[j]; p++) {
            const i64 k = ri[p];
            for (i64 q = dp[k] + 1; q < cp[k + 1]; q++)
                if (mark[ri[q]] != j) return 0;
        }
    }
    return 1;
}
