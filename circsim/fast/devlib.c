/* circsim compiled kernel: the helpers of generated device code.
 *
 * Pasted, with the Ctx declaration, in front of every circuit's device library (the code
 * circsim/fast/codegen.py writes): the expression built-ins (circsim.expr.builtins, the
 * same rules), which the source functions use too (their values are expression trees of
 * time, circsim.devices.waveforms). The step loop (engine.c) never calls these: it is
 * compiled once, without them.
 */
#ifndef M_PI
#define M_PI 3.14159265358979323846 /* math.pi */
#endif
#ifndef M_E
#define M_E 2.7182818284590452354 /* math.e */
#endif

/* ---- helpers of the expression code (circsim.expr.builtins, the same rules) ---------- */
static inline double cs_sgn(double x) { return x > 0.0 ? 1.0 : x < 0.0 ? -1.0 : x == 0.0 ? 0.0 : x; }
static inline double cs_nint(double x) {
    double t = trunc(x);
    if (fabs(x - t) >= 0.5) t += copysign(1.0, x);
    return copysign(t, x);
}
static inline double cs_floor(double x) { return copysign(floor(x), x); }
static inline double cs_ceil(double x) { return copysign(ceil(x), x); }
static inline double cs_trunc(double x) { return copysign(trunc(x), x); }
static inline double cs_limit(double x, double lo, double hi) {
    if (lo > hi) { double s = lo; lo = hi; hi = s; }
    return x < lo ? lo : x > hi ? hi : x;
}
static inline double cs_min(double a, double b) { return b < a ? b : a; }  /* Python min() */
static inline double cs_max(double a, double b) { return b > a ? b : a; }
static inline double cs_sqrt_deriv(double x) { return 0.5 / sqrt(x > 1e-24 ? x : 1e-24); }
static inline double cs_pwrs(double x, double y) { return cs_sgn(x) * pow(fabs(x), y); }
static i64 cs_bisect_right(const double *xs, i64 n, double x) {
    i64 lo = 0, hi = n;
    while (lo < hi) { i64 mid = (lo + hi) / 2; if (x < xs[mid]) hi = mid; else lo = mid + 1; }
    return lo;
}
/* tables: xs then ys, n points each, contiguous */
static double cs_table(double x, const double *p, i64 n) {
    const double *xs = p, *ys = p + n;
    if (x != x) return x;
    if (x <= xs[0]) return ys[0];
    if (x >= xs[n - 1]) return ys[n - 1];
    i64 k = cs_bisect_right(xs, n, x) - 1;
    if (k < 0 || k >= n - 1) return NAN;
    return ys[k] + (ys[k + 1] - ys[k]) * (x - xs[k]) / (xs[k + 1] - xs[k]);
}
static double cs_table_slope(double x, const double *p, i64 n) {
    const double *xs = p, *ys = p + n;
    if (x != x) return x;
    if (x < xs[0] || x >= xs[n - 1]) return 0.0;
    i64 k = cs_bisect_right(xs, n, x) - 1;
    if (k < 0 || k >= n - 1) return NAN;
    return (ys[k + 1] - ys[k]) / (xs[k + 1] - xs[k]);
}

/* table() whose points are not constants: x1,y1,x2,y2,... interleaved, n pairs (the
 * compiled-Python rules of circsim.expr.compile._py_table_dyn: NaN unless the x points
 * ascend strictly, then builtins.table_value / table_slope) */
static i64 cs_dyn_ok(const double *p, i64 n) {
    for (i64 k = 1; k < n; k++)
        if (!(p[2 * k] > p[2 * k - 2])) return 0;
    return 1;
}
static i64 cs_dyn_segment(const double *p, i64 n, double x) {
    i64 lo = 0, hi = n; /* bisect_right over the x points */
    while (lo < hi) { i64 mid = (lo + hi) / 2; if (x < p[2 * mid]) hi = mid; else lo = mid + 1; }
    return lo - 1;
}
static double cs_table_dyn(double x, const double *p, i64 n) {
    if (!cs_dyn_ok(p, n)) return NAN;
    if (x != x) return x;
    if (x <= p[0]) return p[1];
    if (x >= p[2 * (n - 1)]) return p[2 * n - 1];
    i64 k = cs_dyn_segment(p, n, x);
    if (k < 0 || k >= n - 1) return NAN;
    double x0 = p[2 * k], x1 = p[2 * k + 2];
    return p[2 * k + 1] + (p[2 * k + 3] - p[2 * k + 1]) * (x - x0) / (x1 - x0);
}
static double cs_table_slope_dyn(double x, const double *p, i64 n) {
    if (!cs_dyn_ok(p, n)) return NAN;
    if (x != x) return x;
    if (x < p[0] || x >= p[2 * (n - 1)]) return 0.0;
    i64 k = cs_dyn_segment(p, n, x);
    if (k < 0 || k >= n - 1) return NAN;
    return (p[2 * k + 3] - p[2 * k + 1]) / (p[2 * k + 2] - p[2 * k]);
}

/* ---- delayed waves (transmission lines) ------------------------------------------------
 * Wave k of the ring the core records at every accepted point (engine.c, dl_record) at
 * time t, linear between the two records around it; before the first record the first
 * (the start point held since t = −∞), past the last the last (the step never reaches
 * further than the shortest delay). No history yet (the bias point): 0. */
static inline double cs_delayed(const Ctx *c, i64 k, double t) {
    i64 n = c->dl_count, w = 1 + c->n_dl, cap = c->dl_cap, head = c->dl_head;
    if (n == 0) return 0.0;
#define CS_ROW(r) (c->dl_buf + ((head + (r)) % cap) * w)
    if (t <= CS_ROW(0)[0]) return CS_ROW(0)[1 + k];
    if (t >= CS_ROW(n - 1)[0]) return CS_ROW(n - 1)[1 + k];
    i64 lo = 0, hi = n - 1; /* CS_ROW(lo)[0] < t < CS_ROW(hi)[0] */
    while (hi - lo > 1) {
        i64 mid = (lo + hi) / 2;
        if (CS_ROW(mid)[0] <= t) lo = mid; else hi = mid;
    }
    const double *a = CS_ROW(lo), *b = CS_ROW(hi);
#undef CS_ROW
    double f = (t - a[0]) / (b[0] - a[0]);
    return a[1 + k] + f * (b[1 + k] - a[1 + k]);
}
