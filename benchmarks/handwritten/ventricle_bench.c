/* Hand-written integrator of netlists/ventricle_bench.cir (ideal, event-located valves).
 *
 * The paper's Fig. 2a bench written by hand for issue 12's speed of light: the LV as
 * C(t) = 1/E(t) (charge-based) in series with Po, filled from Pv1 through Rv and the mitral
 * valve, ejecting through Ra and the aortic valve into C1, drained by R into Pv2; values
 * from the elaborated netlist (benchmarks/handwritten_ratio.py), step control from trap.h.
 * The valves are circsim's ideal diodes (RON = 0, VFWD = 0: a short when open, an open
 * circuit when shut) with the same switching functions, tolerances and event rule
 * (circsim/devices/diode.py IdealDiode): within a valve state the circuit is linear, so a
 * step is one 2 x 2 solve in closed form (circsim: one LU of its 18 x 18 MNA matrix).
 *
 * States q: the LV charge (volume) q, C1.V(ao).
 *   V(lv) = E(t).q + Po, E(t) = a(t).EMAX + (1 - a(t)).EMIN, a = HILL(MOD(t, T)/TMAX)
 *   dq/dt = Qm - Qa, C1 dao/dt = Qa - (ao - Pv2)/R
 *   Qm = (Pv1 - V(lv))/Rv when the mitral valve is open, else 0; Qa = (V(lv) - ao)/Ra or 0
 * Parameters (after trap.h's): EMAX EMIN PO TMAX RV RA C1 R PV1 PV2 VLV0 IC_AO
 */
#define _POSIX_C_SOURCE 199309L
#include "trap.h"

#define NX 8 /* V(lv) V(ao) Qm Qa V(x_d1.m) V(x_d2.m) q(=V(vol)) (unused slot) */
#define NS 2
#define NOUT 5 /* V(lv) V(vol) V(ao) I(V_MI) I(V_AO) */
#define N_EV 2

enum { X_LV, X_AO, X_QM, X_QA, X_M1, X_M2, X_Q, X_PAD };

typedef struct {
    double emax, emin, po, tmx, period, rv, ra, c1, r, pv1, pv2, vlv0, ic_ao;
    double e;        /* E(t) of the time point being solved */
    int on[2];       /* mitral, aortic */
    double iscale[2]; /* the largest open-valve flow seen (the event tolerance's scale) */
} Model;

static double elastance(const Model *m, double t) {
    const double tn = fmod(t, m->period) / m->tmx;
    const double p1 = pow(fabs(tn / 0.7), 1.9);
    const double a = 1.55 * p1 / (1 + p1) / (1 + pow(fabs(tn / 1.17), 21.9));
    return a * m->emax + (1 - a) * m->emin;
}

static int model_params(Model *m, int argc, char **argv) {
    if (argc != 12) return -1;
    double v[12];
    for (int i = 0; i < 12; i++) v[i] = atof(argv[i]);
    m->emax = v[0]; m->emin = v[1]; m->po = v[2]; m->tmx = v[3]; m->rv = v[4]; m->ra = v[5];
    m->c1 = v[6]; m->r = v[7]; m->pv1 = v[8]; m->pv2 = v[9]; m->vlv0 = v[10]; m->ic_ao = v[11];
    m->iscale[0] = m->iscale[1] = 0.0;
    return 0;
}

static void model_update(Model *m, double t) { m->e = elastance(m, t); }

/* the unknowns from the states (q, ao) and the valve states */
static void fill(const Model *m, double q, double ao, double *x) {
    const double lv = m->e * q + m->po;
    const double qm = m->on[0] ? (m->pv1 - lv) / m->rv : 0.0;
    const double qa = m->on[1] ? (lv - ao) / m->ra : 0.0;
    x[X_LV] = lv; x[X_AO] = ao; x[X_QM] = qm; x[X_QA] = qa;
    x[X_M1] = m->on[0] ? m->pv1 : lv;
    x[X_M2] = m->on[1] ? lv : ao;
    x[X_Q] = q; x[X_PAD] = 0.0;
}

static void model_states(const Model *m, const double *x, double *q) {
    q[0] = x[X_Q];
    q[1] = m->c1 * x[X_AO];
}

/* UIC: q = C(0).IC = VLV0, V(ao) at its IC; a valve is open when it conducts forward */
static void model_start(Model *m, double *x, double *q) {
    m->e = elastance(m, 0.0);
    const double lv = m->e * m->vlv0 + m->po;
    m->on[0] = m->pv1 > lv;
    m->on[1] = lv > m->ic_ao;
    fill(m, m->vlv0, m->ic_ao, x);
    model_states(m, x, q);
}

/* linear within a valve state: one solve, no iteration (the kernel: linear_solve) */
static int model_newton(Model *m, const double *x0, const double *x_ref, double t, double alpha,
                        const double *beta, int min_iter, int itl, double *xn, long *iters) {
    (void)x0; (void)x_ref; (void)t; (void)min_iter; (void)itl;
    const double e = m->e;
    const double gm = m->on[0] ? 1.0 / m->rv : 0.0, ga = m->on[1] ? 1.0 / m->ra : 0.0;
    const double a00 = alpha + (gm + ga) * e, a01 = -ga;
    const double a10 = -ga * e, a11 = alpha * m->c1 + ga + 1.0 / m->r;
    const double b0 = -beta[0] + gm * (m->pv1 - m->po) - ga * m->po;
    const double b1 = -beta[1] + ga * m->po + m->pv2 / m->r;
    const double det = a00 * a11 - a01 * a10;
    *iters = 1;
    if (det == 0.0) return 0;
    fill(m, (b0 * a11 - a01 * b1) / det, (a00 * b1 - a10 * b0) / det, xn);
    return 1;
}

/* circsim/devices/diode.py IdealDiode.switching / tolerance / flip, VFWD = 0, ROFF = inf */
static double model_ev_switching(Model *m, int k, const double *x) {
    if (m->on[k]) return -x[k ? X_QA : X_QM];
    return k ? x[X_LV] - x[X_M2] : m->pv1 - x[X_M1];
}

static double model_ev_tolerance(Model *m, int k, const double *x) {
    if (m->on[k]) {
        const double a = fabs(x[k ? X_QA : X_QM]);
        if (a > m->iscale[k]) m->iscale[k] = a;
        return 1e-3 * RELTOL * m->iscale[k] + ABSTOL;
    }
    const double va = k ? fabs(x[X_LV]) : fabs(m->pv1), vm = fabs(x[k ? X_M2 : X_M1]);
    return 1e-3 * RELTOL * (vm > va ? vm : va) + VNTOL;
}

static void model_ev_flip(Model *m, int k) { m->on[k] = !m->on[k]; }

static void model_outputs(const Model *m, const double *x, double *row) {
    (void)m;
    row[0] = x[X_LV]; row[1] = x[X_Q]; row[2] = x[X_AO]; row[3] = x[X_QM]; row[4] = x[X_QA];
}

#include "trap.h"
