/* Hand-written integrator of benchmarks/cases/lv_closed_loop.cir (Shockley valves).
 *
 * The closed-loop ventricle of issue 8's benchmark, written by hand for issue 12's speed of
 * light: the same equations and values as the netlist (passed on the command line by
 * benchmarks/handwritten_ratio.py from the elaborated circuit), the step control of
 * trap.h (circsim's rules). Fixed structure: the MNA unknowns the kernel checks for
 * convergence are kept (12 of its 14: m1 = la and a1 = lv are the same numbers), but the
 * Newton system is the 5 x 5 one of the states, the valves' companion conductances folded in
 * by hand (a valve in series with its resistor is one conductance Gd/(1 + R.Gd)).
 *
 * States q: Cr.V(la), V(vol) (1 F), Ca.V(ao), Ls.I(Ls), Cs.V(as).
 *   Cr dla/dt = (as - la)/Rs - Qm     dvol/dt = Qm - Qa     Ca dao/dt = Qa - IL
 *   Ls dIL/dt = ao - Rc.IL - as       Cs das/dt = IL - (as - la)/Rs
 *   V(lv) = E(t).(vol - V0), E(t) = EMIN + (EMAX - EMIN).LIMIT(HILL(MOD(t, T)/TMX), 0, 1)
 *   Qm = Id(V(m2) - V(lv)), V(m2) = la - Rm.Qm;  Qa = Id(V(lv) - V(a2)), V(a2) = ao + Ra.Qa
 *   Id: SPICE's diode (IS, N at 27 C, GMIN in parallel), limited by pnjlim, with SPICE's
 *   device convergence test, as circsim's kernel (circsim/fast/codegen.py) does it.
 * Parameters (after trap.h's): EMAX EMIN V0 TMX CR RM CA RA RC LS CS RS IS N
 *   IC_LA IC_VOL IC_AO IC_AS
 */
#define _POSIX_C_SOURCE 199309L
#include "trap.h"

#define NX 12 /* la m2 lv vol a2 ao x as | I(Vmi) I(ELV) I(Vao) I(Ls) */
#define NS 5
#define NOUT 5 /* V(lv) V(vol) V(ao) I(Vmi) I(Vao) */
#define N_EV 0
#define GMIN 1e-12

enum { X_LA, X_M2, X_LV, X_VOL, X_A2, X_AO, X_X, X_AS, X_QM, X_IE, X_QA, X_IL };

typedef struct {
    double is, vte, vcrit;
    double vold;          /* limiting reference */
    int has;              /* a previous linearisation exists (device convergence test) */
    double l0, l1, l2;    /* its vd, id, gd */
} Diode;

typedef struct {
    double emax, emin, v0, tmx, period, cr, rm, ca, ra, rc, ls, cs, rs;
    double ic_la, ic_vol, ic_ao, ic_as;
    double e; /* E(t) of the time point being solved */
    Diode dm, da;
} Model;

static double act_e(const Model *m, double t) {
    const double tn = fmod(t, m->period) / m->tmx;
    const double p1 = pow(fabs(tn / 0.7), 1.9);
    double a = 1.55 * p1 / (1 + p1) / (1 + pow(fabs(tn / 1.17), 21.9));
    a = a < 0 ? 0 : a > 1 ? 1 : a;
    return m->emin + (m->emax - m->emin) * a;
}

static double pnjlim(double vnew, double vold, double vt, double vcrit, int *lim) {
    if (vnew > vcrit && fabs(vnew - vold) > 2 * vt) {
        if (vold > 0) {
            const double arg = 1 + (vnew - vold) / vt;
            vnew = arg > 0 ? vold + vt * log(arg) : vcrit;
        } else
            vnew = vt * log(vnew / vt);
        *lim = 1;
        return vnew;
    }
    *lim = 0;
    return vnew;
}

static void shockley(const Diode *d, double vd, double *id, double *gd) {
    if (vd >= -3 * d->vte) {
        const double u = vd / d->vte;
        if (u > 700.0) {
            const double e = exp(700.0);
            *id = d->is * (e * (1 + u - 700.0) - 1) + GMIN * vd;
            *gd = d->is * e / d->vte + GMIN;
            return;
        }
        const double e = exp(u);
        *id = d->is * (e - 1) + GMIN * vd;
        *gd = d->is * e / d->vte + GMIN;
        return;
    }
    double arg = 3 * d->vte / (vd * M_E); /* no breakdown (BV infinite) */
    arg = arg * arg * arg;
    *id = -d->is * (1 + arg) + GMIN * vd;
    *gd = d->is * 3 * arg / vd + GMIN;
}

/* the companion model at vd: i = gd.vd + ieq; sets *limited as the kernel does */
static void diode_load(Diode *d, double vd, double *gd_out, double *ieq, int *limited) {
    int lim;
    const double vl = pnjlim(vd, d->vold, d->vte, d->vcrit, &lim);
    if (lim) *limited = 1;
    d->vold = vl;
    double id, gd;
    shockley(d, vl, &id, &gd);
    if (d->has && !lim) {
        const double pred = d->l1 + d->l2 * (vl - d->l0);
        if (fabs(pred - id) > RELTOL * max2(fabs(id), fabs(pred)) + ABSTOL) *limited = 1;
    }
    d->has = 1; d->l0 = vl; d->l1 = id; d->l2 = gd;
    *gd_out = gd;
    *ieq = id - gd * vl;
}

#define N5 5
/* Gaussian elimination with partial pivoting, 5 x 5 (constant bounds: unrolled by cc) */
static int solve5(double a[N5][N5], double b[N5]) {
    for (int k = 0; k < N5; k++) {
        int p = k;
        for (int i = k + 1; i < N5; i++) if (fabs(a[i][k]) > fabs(a[p][k])) p = i;
        if (a[p][k] == 0.0) return -1;
        if (p != k) {
            for (int j = 0; j < N5; j++) { const double s = a[k][j]; a[k][j] = a[p][j]; a[p][j] = s; }
            const double s = b[k]; b[k] = b[p]; b[p] = s;
        }
        const double inv = 1.0 / a[k][k];
        for (int i = k + 1; i < N5; i++) {
            const double l = a[i][k] * inv;
            if (l == 0.0) continue;
            for (int j = k + 1; j < N5; j++) a[i][j] -= l * a[k][j];
            b[i] -= l * b[k];
        }
    }
    for (int i = N5 - 1; i >= 0; i--) {
        double s = b[i];
        for (int j = i + 1; j < N5; j++) s -= a[i][j] * b[j];
        b[i] = s / a[i][i];
    }
    return 0;
}

static int model_params(Model *m, int argc, char **argv) {
    if (argc != 18) return -1;
    double v[18];
    for (int i = 0; i < 18; i++) v[i] = atof(argv[i]);
    m->emax = v[0]; m->emin = v[1]; m->v0 = v[2]; m->tmx = v[3];
    m->cr = v[4]; m->rm = v[5]; m->ca = v[6]; m->ra = v[7]; m->rc = v[8]; m->ls = v[9];
    m->cs = v[10]; m->rs = v[11];
    const double vt = 1.380649e-23 * 300.15 / 1.602176634e-19; /* kT/q at TNOM 27 C */
    Diode d = {0};
    d.is = v[12];
    d.vte = v[13] * vt;
    d.vcrit = d.vte * log(d.vte / (M_SQRT2 * d.is));
    m->dm = d;
    m->da = d;
    m->ic_la = v[14]; m->ic_vol = v[15]; m->ic_ao = v[16]; m->ic_as = v[17];
    return 0;
}

static void model_update(Model *m, double t) { m->e = act_e(m, t); }

static void model_states(const Model *m, const double *x, double *q) {
    q[0] = m->cr * x[X_LA];
    q[1] = x[X_VOL];
    q[2] = m->ca * x[X_AO];
    q[3] = m->ls * x[X_IL];
    q[4] = m->cs * x[X_AS];
}

/* the valve with resistor r across the pressure difference dp: vd and its flow (bisection,
 * the flow is monotonic in vd) */
static double valve_start(const Diode *d, double r, double dp, double *q) {
    double lo = dp < 0 ? dp : 0, hi = dp > 0 ? dp : 0, id, gd;
    for (int k = 0; k < 200; k++) {
        const double mid = 0.5 * (lo + hi);
        shockley(d, mid, &id, &gd);
        if (mid + r * id > dp) hi = mid; else lo = mid;
    }
    shockley(d, 0.5 * (lo + hi), &id, &gd);
    *q = id;
    return 0.5 * (lo + hi);
}

/* UIC: the capacitors and the inductor at their initial values, the valves solved */
static void model_start(Model *m, double *x, double *q) {
    m->e = act_e(m, 0.0);
    const double lv = m->e * (m->ic_vol - m->v0);
    double qm, qa;
    const double vdm = valve_start(&m->dm, m->rm, m->ic_la - lv, &qm);
    const double vda = valve_start(&m->da, m->ra, lv - m->ic_ao, &qa);
    x[X_LA] = m->ic_la; x[X_VOL] = m->ic_vol; x[X_AO] = m->ic_ao; x[X_AS] = m->ic_as;
    x[X_IL] = 0.0; x[X_LV] = lv; x[X_M2] = lv + vdm; x[X_A2] = lv - vda; x[X_X] = m->ic_ao;
    x[X_QM] = qm; x[X_QA] = qa; x[X_IE] = qa - qm;
    model_states(m, x, q);
}

static int model_newton(Model *m, const double *x0, const double *x_ref, double t, double alpha,
                        const double *beta, int min_iter, int itl, double *xn, long *iters) {
    (void)t;
    double x[NX];
    memcpy(x, x0, sizeof x);
    const double *xr = x_ref ? x_ref : x;
    m->dm.vold = xr[X_M2] - xr[X_LV];
    m->da.vold = xr[X_LV] - xr[X_A2];
    const double e = m->e, grs = 1.0 / m->rs;
    for (int it = 1; it <= itl; it++) {
        int limited = 0;
        double gdm, iem, gda, iea;
        diode_load(&m->dm, x[X_M2] - x[X_LV], &gdm, &iem, &limited);
        diode_load(&m->da, x[X_LV] - x[X_A2], &gda, &iea, &limited);
        /* valve + resistor: Q = G.(p_in - p_out) + J */
        const double km = 1.0 / (1 + m->rm * gdm), ka = 1.0 / (1 + m->ra * gda);
        const double gm = gdm * km, jm = iem * km, ga = gda * ka, ja = iea * ka;
        const double ev0 = e * m->v0;
        /* unknowns la vol ao IL as; V(lv) = e.vol - e.V0 */
        double a[N5][N5] = {
            {alpha * m->cr + grs + gm, -gm * e, 0, 0, -grs},
            {-gm, alpha + (gm + ga) * e, -ga, 0, 0},
            {0, -ga * e, alpha * m->ca + ga, 1, 0},
            {0, 0, -1, alpha * m->ls + m->rc, 1},
            {-grs, 0, 0, -1, alpha * m->cs + grs},
        };
        double b[N5] = {
            -beta[0] - gm * ev0 - jm,
            -beta[1] + (gm + ga) * ev0 + jm - ja,
            -beta[2] - ga * ev0 + ja,
            -beta[3],
            -beta[4],
        };
        if (solve5(a, b) != 0) { memcpy(xn, x, sizeof x); *iters = it; return 0; }
        const double la = b[0], vol = b[1], ao = b[2], il = b[3], as = b[4];
        const double lv = e * vol - ev0;
        const double qm = gm * (la - lv) + jm, qa = ga * (lv - ao) + ja;
        xn[X_LA] = la; xn[X_M2] = la - m->rm * qm; xn[X_LV] = lv; xn[X_VOL] = vol;
        xn[X_A2] = ao + m->ra * qa; xn[X_AO] = ao; xn[X_X] = ao - m->rc * il; xn[X_AS] = as;
        xn[X_QM] = qm; xn[X_IE] = qa - qm; xn[X_QA] = qa; xn[X_IL] = il;
        double s = 0.0, emax = -INFINITY;
        for (int i = 0; i < NX; i++) s += xn[i];
        if (!isfinite(s)) { memcpy(xn, x, sizeof x); *iters = it; return 0; }
        for (int i = 0; i < NX; i++) {
            const double ex = fabs(xn[i] - x[i]) - RELTOL * max2(fabs(xn[i]), fabs(x[i])) -
                              (i < X_QM ? VNTOL : ABSTOL);
            if (ex > emax) emax = ex;
        }
        memcpy(x, xn, sizeof x);
        if (emax <= 0.0 && !limited && it >= min_iter) { *iters = it; return 1; }
    }
    memcpy(xn, x, sizeof x);
    *iters = itl;
    return 0;
}

static void model_outputs(const Model *m, const double *x, double *row) {
    (void)m;
    row[0] = x[X_LV]; row[1] = x[X_VOL]; row[2] = x[X_AO]; row[3] = x[X_QM]; row[4] = x[X_QA];
}

#include "trap.h"
