/* Hand-written integrator of benchmarks/cases/lv_closed_loop.cir (Shockley valves), and,
 * compiled with -DIDEAL_VALVES, of its ideal-valve twin (generated/lv_closed_loop_ideal.cir).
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
 *   IDEAL_VALVES: circsim's ideal diode (RON = 0, VFWD = 0) instead, event-located with the
 *   switching functions and tolerances of circsim/devices/diode.py IdealDiode; linear within
 *   a valve state, so one solve a step (the same 5 x 5, the valve conductance 1/R or 0).
 * Parameters (after trap.h's): EMAX EMIN V0 TMX CR RM CA RA RC LS CS RS IS N
 *   IC_LA IC_VOL IC_AO IC_AS
 */
#define _POSIX_C_SOURCE 199309L
#include "trap.h"

#define NX 12 /* la m2 lv vol a2 ao x as | I(Vmi) I(ELV) I(Vao) I(Ls) */
#define NS 5
#define NOUT 5 /* V(lv) V(vol) V(ao) I(Vmi) I(Vao) */
#ifdef IDEAL_VALVES
#define N_EV 2
#else
#define N_EV 0
#endif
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
    int on[2];        /* IDEAL_VALVES: mitral, aortic open */
    double iscale[2]; /* the largest open-valve flow seen (the event tolerance's scale) */
} Model;

static double act_e(const Model *m, double t) {
    const double tn = fmod(t, m->period) / m->tmx;
    const double p1 = pow(fabs(tn / 0.7), 1.9);
    double a = 1.55 * p1 / (1 + p1) / (1 + pow(fabs(tn / 1.17), 21.9));
    a = a < 0 ? 0 : a > 1 ? 1 : a;
    return m->emin + (m->emax - m->emin) * a;
}

#ifndef IDEAL_VALVES /* the Shockley valve: SPICE's diode, limiting and convergence test */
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
#endif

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
    m->iscale[0] = m->iscale[1] = 0.0;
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

#ifndef IDEAL_VALVES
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
#endif

/* UIC: the capacitors and the inductor at their initial values, the valves solved */
static void model_start(Model *m, double *x, double *q) {
    m->e = act_e(m, 0.0);
    const double lv = m->e * (m->ic_vol - m->v0);
    double qm, qa, vdm, vda;
#ifdef IDEAL_VALVES
    /* a valve is open when it conducts forward (the bias point's valve states) */
    m->on[0] = m->ic_la > lv;
    m->on[1] = lv > m->ic_ao;
    qm = m->on[0] ? (m->ic_la - lv) / m->rm : 0.0;
    qa = m->on[1] ? (lv - m->ic_ao) / m->ra : 0.0;
    vdm = m->on[0] ? 0.0 : m->ic_la - lv;
    vda = m->on[1] ? 0.0 : lv - m->ic_ao;
#else
    vdm = valve_start(&m->dm, m->rm, m->ic_la - lv, &qm);
    vda = valve_start(&m->da, m->ra, lv - m->ic_ao, &qa);
#endif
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
#ifdef IDEAL_VALVES
    (void)x_ref; (void)min_iter;
    itl = 1; /* linear: one solve, accepted as it is (the kernel's linear_solve) */
#endif
    const double *xr = x_ref ? x_ref : x;
    m->dm.vold = xr[X_M2] - xr[X_LV];
    m->da.vold = xr[X_LV] - xr[X_A2];
    const double e = m->e, grs = 1.0 / m->rs;
    for (int it = 1; it <= itl; it++) {
        int limited = 0;
#ifdef IDEAL_VALVES
        /* an open ideal valve is a short: the branch is its resistor */
        const double gm = m->on[0] ? 1.0 / m->rm : 0.0, ga = m->on[1] ? 1.0 / m->ra : 0.0;
        const double jm = 0.0, ja = 0.0;
#else
        double gdm, iem, gda, iea;
        diode_load(&m->dm, x[X_M2] - x[X_LV], &gdm, &iem, &limited);
        diode_load(&m->da, x[X_LV] - x[X_A2], &gda, &iea, &limited);
        /* valve + resistor: Q = G.(p_in - p_out) + J */
        const double km = 1.0 / (1 + m->rm * gdm), ka = 1.0 / (1 + m->ra * gda);
        const double gm = gdm * km, jm = iem * km, ga = gda * ka, ja = iea * ka;
#endif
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
#ifdef IDEAL_VALVES
        (void)emax; (void)limited;
        *iters = 1;
        return 1;
#else
        memcpy(x, xn, sizeof x);
        if (emax <= 0.0 && !limited && it >= min_iter) { *iters = it; return 1; }
#endif
    }
    memcpy(xn, x, sizeof x);
    *iters = itl;
    return 0;
}

#ifdef IDEAL_VALVES
/* circsim/devices/diode.py IdealDiode.switching / tolerance / flip, VFWD = 0, ROFF = inf;
 * Dm is m2 -> lv, Da is a1 (= lv) -> a2 */
static double model_ev_switching(Model *m, int k, const double *x) {
    if (m->on[k]) return -x[k ? X_QA : X_QM];
    return k ? x[X_LV] - x[X_A2] : x[X_M2] - x[X_LV];
}

static double model_ev_tolerance(Model *m, int k, const double *x) {
    if (m->on[k]) {
        const double a = fabs(x[k ? X_QA : X_QM]);
        if (a > m->iscale[k]) m->iscale[k] = a;
        return 1e-3 * RELTOL * m->iscale[k] + ABSTOL;
    }
    const double va = fabs(x[k ? X_LV : X_M2]), vb = fabs(x[k ? X_A2 : X_LV]);
    return 1e-3 * RELTOL * (vb > va ? vb : va) + VNTOL;
}

static void model_ev_flip(Model *m, int k) { m->on[k] = !m->on[k]; }
#endif

static void model_outputs(const Model *m, const double *x, double *row) {
    (void)m;
    row[0] = x[X_LV]; row[1] = x[X_VOL]; row[2] = x[X_AO]; row[3] = x[X_QM]; row[4] = x[X_QA];
}

#include "trap.h"
