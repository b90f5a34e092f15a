/* circsim compiled transient kernel: the generic part (the "core").
 *
 * The one engine's step loop and bias point (driven by circsim/fast/transient.py, its
 * step-control facts in circsim/fast/stepping.py, judged by tests/reference): slot
 * assembly into a dense matrix, Newton with SPICE's convergence test, the
 * divided-difference truncation error (charges, and valve currents), breakpoints from a list the Python side refills,
 * ideal-valve event location. It is compiled once per machine (and compiler), not once per
 * circuit: the device code (dev_update, dev_init_newton, dev_load, ev_*, fl_value) is a
 * small library of its own, generated per netlist structure by circsim/fast/codegen.py,
 * and reached through the function pointers of Ctx. The Ctx declaration (and the
 * step-control constants of circsim/fast/stepping.py) are pasted where the marker is. No I/O, no
 * allocation: every array belongs to the Python side.
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

typedef int64_t i64;
#define CS_I64

/*@CTX@*/

enum { ST_DONE = 0, ST_FULL = 1, ST_PAUSE = 2, ST_NEED_BP = 3, ST_NEED_MEM = 4 };
enum { ER_TSTEP = -1, ER_NEWTON = -2, ER_CHATTER = -3, ER_LOCATE = -4, ER_SINGULAR = -5 };
enum { C_START, C_LTE, C_TMAX, C_BP, C_EVENT, C_NEWTON, C_STOP, C_RESTART, C_GROW };

/*@SPARSE@*/

/* ---- dense LU with partial pivoting on row-scaled candidates ------------------------ */
/* The pivot of column k is the row whose entry is largest against that row's largest
 * entry of A ("implicit" row scaling: the factor is of A itself). Plain partial pivoting
 * (LAPACK dgetf2's choice) is not blind to units: at a small step a node's row carries
 * C/h ~ 1e14 beside the ±5 of a behavioural conductance's control input, so it pivoted
 * circulation_reflex's V(rsp) (a source's unknown, its own row 1) on the periphery node's
 * row, and V(rsp) came out as that row's rounding (0.4 V at h = 5e-14 s), which Newton never
 * accepts: each cut of h made C/h and the rounding larger, down to "Newton failed". The
 * sparse LU scales its tests the same way (sparse.c). scale: n doubles of scratch. */
static int lu_factor(i64 n, double *a, i64 *piv, double *scale) {
    for (i64 i = 0; i < n; i++) {
        double m = 0.0;
        const double *ri = a + i * n;
        for (i64 j = 0; j < n; j++) if (fabs(ri[j]) > m) m = fabs(ri[j]);
        /* a zero row stays zero (its pivot is 0: singular); a row with an infinite entry
         * is left unscaled, so that entry is chosen as before and the step fails on it */
        scale[i] = m > 0.0 && m < INFINITY ? 1.0 / m : 1.0;
    }
    for (i64 k = 0; k < n; k++) {
        i64 p = k;
        double m = fabs(a[k * n + k]), ms = m * scale[k];
        for (i64 i = k + 1; i < n; i++) {
            const double v = fabs(a[i * n + k]), vs = v * scale[i];
            if (vs > ms) { ms = vs; m = v; p = i; }
        }
        piv[k] = p;
        if (m != m) return -2; /* NaN: numpy's solve would give a NaN solution */
        if (m == 0.0) return -1;
        if (p != k) {
            for (i64 j = 0; j < n; j++) { double s = a[k * n + j]; a[k * n + j] = a[p * n + j]; a[p * n + j] = s; }
            const double s = scale[k]; scale[k] = scale[p]; scale[p] = s;
        }
        double inv = 1.0 / a[k * n + k];
        for (i64 i = k + 1; i < n; i++) {
            double l = a[i * n + k];
            if (l == 0.0) continue;
            l *= inv;
            a[i * n + k] = l;
            const double *rk = a + k * n;
            double *ri = a + i * n;
            for (i64 j = k + 1; j < n; j++) ri[j] -= l * rk[j];
        }
    }
    return 0;
}

static void lu_solve(i64 n, const double *a, const i64 *piv, double *b) {
    for (i64 k = 0; k < n; k++)
        if (piv[k] != k) { double s = b[k]; b[k] = b[piv[k]]; b[piv[k]] = s; }
    for (i64 i = 1; i < n; i++) {
        double s = b[i];
        const double *ri = a + i * n;
        for (i64 j = 0; j < i; j++) s -= ri[j] * b[j];
        b[i] = s;
    }
    for (i64 i = n - 1; i >= 0; i--) {
        double s = b[i];
        const double *ri = a + i * n;
        for (i64 j = i + 1; j < n; j++) s -= ri[j] * b[j];
        b[i] = s / ri[i];
    }
}

/* ---- the linear solver: dense LU, or the sparse LU of sparse.c on the pattern ----- */
/* Factor matrix data A (the pattern's values). When the sparse plan in use refuses the
 * values, the run's other plans are tried in the order they were made (c->sp_kept: n_kept
 * pairs of plan and lu addresses, kept by circsim/fast/plans.py; a valve circuit switches
 * between a few orders at its openings and closings), and only when none suits is one made
 * anew by Python (c->replan, on the values copied into c->J), after the others. A fixed
 * order of tries, not "most recently successful first": a run that finds an earlier run's
 * plans on disk then takes, at every refusal, the plan that run made there, and repeats it
 * bit for bit. 0, -1: singular, -2: a NaN pivot (dense only). */
static int factor(Ctx *c, const double *A) {
    if (!c->sparse) {
        memcpy(c->lu, A, sizeof(double) * c->size);
        return lu_factor(c->n, c->lu, c->piv, c->sp_work); /* sp_work: the sparse LU's */
    }
    if (c->sp_plan != NULL && sp_factor(c->sp_plan, A, c->sp_lu) == 0) return 0;
    for (i64 k = 0; k < c->n_kept; k++) {
        i64 *plan = (i64 *)(intptr_t)c->sp_kept[2 * k];
        double *lu = (double *)(intptr_t)c->sp_kept[2 * k + 1];
        if (plan == c->sp_plan || sp_factor(plan, A, lu) != 0) continue;
        c->sp_plan = plan;
        c->sp_lu = lu;
        c->plan_changes++;
        return 0;
    }
    if (A != c->J) memcpy(c->J, A, sizeof(double) * c->size);
    /* a plan Python hands back has factored these very values (plans.PlanSet.factor) */
    if (c->replan() != 0) return -1;
    return sp_factor(c->sp_plan, A, c->sp_lu) == 0 ? 0 : -1;
}

/* the sparse LU for Python (circsim.fast.plans.PlanSet checks and factors plans) */
CS_EXPORT int ck_sp_factor(const i64 *plan, const double *a, double *lu) { return sp_factor(plan, a, lu); }
CS_EXPORT int ck_sp_valid(const i64 *plan, i64 len, i64 n, const i64 *aptr, const i64 *rows,
                          i64 *work) {
    return sp_valid(plan, len, n, aptr, rows, work);
}
CS_EXPORT void ck_sp_solve(const i64 *plan, const double *lu, double *b, double *work) {
    sp_solve(plan, lu, b, work);
}

static void solve(Ctx *c, double *b) {
    if (c->sparse) sp_solve(c->sp_plan, c->sp_lu, b, c->sp_work);
    else lu_solve(c->n, c->lu, c->piv, b);
}

/* ---- assembly ---------------------------------------------------------------------- */
static void base_matrix(Ctx *c, double alpha) {
    i64 nn = c->size;
    double *J = c->J0;
    if (alpha != 0.0)
        for (i64 i = 0; i < nn; i++) J[i] = c->JG[i] + alpha * c->JS[i];
    else
        memcpy(J, c->JG, sizeof(double) * nn);
    for (i64 k = 0; k < c->n_tvg; k++) {
        i64 p = c->tvg_pos[k];
        if (p >= 0) J[p] += c->tvg[k];
    }
    if (alpha != 0.0)
        for (i64 k = 0; k < c->n_tvs_exp; k++) {
            i64 p = c->tvs_pos[k];
            if (p >= 0) J[p] += alpha * c->tvs_sign[k] * c->tvs[c->tvs_slot[k]];
        }
}

static void base_rhs(Ctx *c, const double *beta) {
    memcpy(c->rhs0, c->b_const, sizeof(double) * c->n);
    for (i64 k = 0; k < c->n_tvb; k++) {
        i64 r = c->tvb_rows[k];
        if (r >= 0) c->rhs0[r] += c->tvb[k];
    }
    if (beta)
        for (i64 j = 0; j < c->n_p; j++) c->rhs0[c->p_rows[j]] -= c->p_signs[j] * beta[c->p_states[j]];
}

/* q = S·x + S_tv·x (+ the nonlinear charges linearised at x_load) */
static void states(Ctx *c, const double *x, const double *x_load, double *q) {
    for (i64 k = 0; k < c->ns; k++) q[k] = 0.0;
    for (i64 e = 0; e < c->n_s; e++) q[c->s_k[e]] += c->s_v[e] * x[c->s_c[e]];
    for (i64 e = 0; e < c->n_tvs; e++)
        if (c->tvs_c[e] >= 0) q[c->tvs_k[e]] += c->tvs[e] * x[c->tvs_c[e]];
    if (c->n_nlq) {
        double *qn = c->work_q;
        for (i64 j = 0; j < c->n_nlq; j++) qn[j] = c->nlq[j];
        if (c->n_nls && x_load)
            for (i64 e = 0; e < c->n_nls; e++) {
                i64 col = c->nls_c[e];
                if (col >= 0) qn[c->nls_qslot[e]] += c->nls[e] * (x[col] - x_load[col]);
            }
        for (i64 j = 0; j < c->n_nlq; j++) q[c->nlq_states[j]] += qn[j];
    }
}

/* Solve J0·x = rhs0 for a linear circuit, refactoring only when J0's values changed. */
static int linear_solve(Ctx *c, double *x) {
    i64 n = c->n, nn = c->size;
    if (!c->lu_valid || memcmp(c->J0, c->lu_data, sizeof(double) * nn) != 0) {
        memcpy(c->lu_data, c->J0, sizeof(double) * nn);
        c->factorizations++;
        if (factor(c, c->J0) != 0) { c->lu_valid = 0; memcpy(c->J, c->J0, sizeof(double) * nn); return ER_SINGULAR; }
        c->lu_valid = 1;
    }
    memcpy(x, c->rhs0, sizeof(double) * n);
    solve(c, x);
    double s = 0.0;
    for (i64 i = 0; i < n; i++) s += x[i];
    if (!isfinite(s)) { memcpy(c->J, c->J0, sizeof(double) * nn); return ER_SINGULAR; }
    return 0;
}

/* The bias point's temporary entries (Assembler.extra_*): conductances to ground on the
 * diagonal (gmin shunts and stepping), then the holds of .IC/.NODESET/IC= (positions in
 * the pattern, values, and their right-hand side). NULL in the transient. */
typedef struct {
    const double *diag;     /* n conductances, or NULL */
    const i64 *diag_pos;    /* n positions of the diagonal (-1: not in the pattern) */
    i64 n_hold;
    const i64 *hold_pos;
    const double *hold_vals;
    const double *hold_rhs; /* n, or NULL when there is no hold */
} Extra;

static void add_extra(Ctx *c, const Extra *e) {
    double *J = c->J0;
    if (e->diag)
        for (i64 i = 0; i < c->n; i++)
            if (e->diag_pos[i] >= 0) J[e->diag_pos[i]] += e->diag[i];
    for (i64 k = 0; k < e->n_hold; k++)
        if (e->hold_pos[k] >= 0) J[e->hold_pos[k]] += e->hold_vals[k];
    if (e->hold_rhs)
        for (i64 i = 0; i < c->n; i++) c->rhs0[i] += e->hold_rhs[i];
}

/* Newton from x0 (see Assembler.newton); the result in c->xnew. Returns 1 converged,
 * 0 not converged (c->worst set), ER_SINGULAR. `extra`: the bias point's entries. */
static int newton_x(Ctx *c, const double *x0, double t, double alpha, const double *beta,
                    i64 max_iter, i64 min_iter, const double *x_ref, i64 *iters,
                    const Extra *extra) {
    i64 n = c->n, nn = c->size;
    c->have_x_load = 0;
    base_matrix(c, alpha);
    base_rhs(c, beta);
    if (extra) add_extra(c, extra);
    if (c->n_nl == 0) {
        *iters = 1;
        int r = linear_solve(c, c->xnew);
        return r < 0 ? r : 1;
    }
    double *x = c->xit;
    memcpy(x, x0, sizeof(double) * n);
    c->dev_init_newton(c, x_ref ? x_ref : x);
    int has_q = c->n_nlq && alpha != 0.0;
    c->worst = -1;
    for (i64 it = 1; it <= max_iter; it++) {
        int limited = 0;
        c->dev_load(c, x, t, &limited);
        double *J = c->J, *rhs = c->rhs;
        memcpy(J, c->J0, sizeof(double) * nn);
        for (i64 k = 0; k < c->n_nlg; k++) { i64 p = c->nlg_pos[k]; if (p >= 0) J[p] += c->nlg[k]; }
        memcpy(rhs, c->rhs0, sizeof(double) * n);
        for (i64 k = 0; k < c->n_nlrhs; k++) { i64 r = c->nlrhs_rows[k]; if (r >= 0) rhs[r] += c->nlrhs[k]; }
        if (has_q) {
            for (i64 k = 0; k < c->n_nls_exp; k++) {
                i64 p = c->nls_pos[k];
                if (p >= 0) J[p] += alpha * c->nls_sign[k] * c->nls[c->nls_slot[k]];
            }
            double *comp = c->work_q, *qv = c->work_s, *pv = c->work_n;
            for (i64 j = 0; j < c->n_nlq; j++) comp[j] = -c->nlq[j];
            for (i64 e = 0; e < c->n_nls; e++) {
                i64 col = c->nls_c[e];
                if (col >= 0) comp[c->nls_qslot[e]] += c->nls[e] * x[col];
            }
            for (i64 k = 0; k < c->ns; k++) qv[k] = 0.0;
            for (i64 j = 0; j < c->n_nlq; j++) qv[c->nlq_states[j]] += comp[j];
            for (i64 i = 0; i < n; i++) pv[i] = 0.0;
            for (i64 j = 0; j < c->n_p; j++) pv[c->p_rows[j]] += c->p_signs[j] * qv[c->p_states[j]];
            for (i64 i = 0; i < n; i++) rhs[i] += alpha * pv[i];
        }
        c->factorizations++;
        c->lu_valid = 0;
        int fr = factor(c, J);
        if (fr == -2) {  /* non-finite matrix: as a non-finite solution, the step is cut */
            c->worst = 0;
            memcpy(c->xnew, x, sizeof(double) * n);
            *iters = it;
            return 0;
        }
        if (fr != 0) { *iters = it; return ER_SINGULAR; }
        double *xn = c->xnew;
        memcpy(xn, rhs, sizeof(double) * n);
        solve(c, xn);
        double s = 0.0;
        for (i64 i = 0; i < n; i++) s += xn[i];
        if (!isfinite(s)) {
            c->worst = 0;
            for (i64 i = 0; i < n; i++) if (!isfinite(xn[i])) { c->worst = i; break; }
            memcpy(xn, x, sizeof(double) * n);
            *iters = it;
            return 0;
        }
        double emax = -INFINITY;
        i64 imax = 0;
        for (i64 i = 0; i < n; i++) {
            double ax = fabs(xn[i]), ao = fabs(x[i]);
            double ex = fabs(xn[i] - x[i]) - c->reltol * (ax >= ao ? ax : ao) - c->atol[i];
            if (ex > emax) { emax = ex; imax = i; }
        }
        memcpy(c->x_load, x, sizeof(double) * n);
        c->have_x_load = 1;
        memcpy(x, xn, sizeof(double) * n);
        if (emax <= 0.0) {
            if (!limited && it >= min_iter) { *iters = it; return 1; }
        } else
            c->worst = imax;
    }
    memcpy(c->xnew, x, sizeof(double) * n);
    *iters = max_iter;
    return 0;
}

static int newton(Ctx *c, const double *x0, double t, double alpha, const double *beta,
                  i64 max_iter, i64 min_iter, const double *x_ref, i64 *iters) {
    return newton_x(c, x0, t, alpha, beta, max_iter, min_iter, x_ref, iters, NULL);
}

/* ---- the bias point (tests/reference/bias.py has the same steps) ------------------- */
enum { ER_OP_NEWTON = -6, ER_OP_VALVES = -7 };
enum { OP_NEWTON = 0, OP_GMIN = 1, OP_SOURCE = 2 };

/* What one bias point is given (operating_point's arguments and System facts). */
typedef struct {
    double t;
    i64 itl1;
    const double *shunt;   /* n: GMIN on the nodes without a DC path, 0 elsewhere */
    const double *is_node; /* n: 1.0 for node voltages */
    const double *gsteps;  /* the gmin-stepping conductances, largest first (dcop.gmin_steps) */
    i64 n_gsteps;
    double *work;          /* 3n scratch */
    i64 *stats;            /* [0] Newton iterations (added to), [1] method (OP_*) */
} Op;

/* _robust_newton: Newton, then gmin stepping, then source stepping, from x (which holds
 * the solution on success). 1, ER_SINGULAR or ER_OP_NEWTON (c->worst: the unknown). */
static int robust_newton(Ctx *c, double *x, const Op *o, Extra *e) {
    i64 n = c->n, it = 0;
    double t = o->t;
    c->source_scale = 1.0;
    c->dev_update(c, t, t);
    e->diag = o->shunt;
    int r = newton_x(c, x, t, 0.0, NULL, o->itl1, 2, NULL, &it, e);
    o->stats[0] += it;
    if (r < 0) return r;
    if (r == 1) { memcpy(x, c->xnew, sizeof(double) * n); return 1; }
    /* gmin stepping: a large conductance to ground on every node, relaxed decade by decade */
    o->stats[1] = OP_GMIN;
    double *xg = o->work, *diag = o->work + n;
    memcpy(xg, x, sizeof(double) * n);
    int ok = 1;
    for (i64 k = 0; k < o->n_gsteps; k++) {
        double g = o->gsteps[k];
        for (i64 i = 0; i < n; i++) diag[i] = o->shunt[i] + g * o->is_node[i];
        e->diag = diag;
        r = newton_x(c, xg, t, 0.0, NULL, o->itl1, 2, NULL, &it, e);
        o->stats[0] += it;
        if (r < 0) return r;
        if (r == 0) { ok = 0; break; }
        memcpy(xg, c->xnew, sizeof(double) * n);
    }
    if (ok) {
        e->diag = o->shunt;
        r = newton_x(c, xg, t, 0.0, NULL, o->itl1, 2, NULL, &it, e);
        o->stats[0] += it;
        if (r < 0) return r;
        if (r == 1) { memcpy(x, c->xnew, sizeof(double) * n); return 1; }
    }
    /* source stepping: ramp every independent source from 0 to its value */
    o->stats[1] = OP_SOURCE;
    e->diag = o->shunt;
    double *xs = o->work + 2 * n;
    for (i64 i = 0; i < n; i++) xs[i] = 0.0;
    double scale = 0.0, step = 0.1;
    while (scale < 1.0) {
        double trial = scale + step < 1.0 ? scale + step : 1.0;
        c->source_scale = trial;
        c->dev_update(c, t, t);
        r = newton_x(c, xs, t, 0.0, NULL, o->itl1, 2, NULL, &it, e);
        o->stats[0] += it;
        if (r < 0) return r;
        if (r == 1) {
            memcpy(xs, c->xnew, sizeof(double) * n);
            scale = trial;
            step = step * 2 < 0.25 ? step * 2 : 0.25;
        } else {
            step /= 4;
            if (step < 1e-6) { c->source_scale = 1.0; return ER_OP_NEWTON; }
        }
    }
    c->source_scale = 1.0;
    c->dev_update(c, t, t);
    memcpy(x, xs, sizeof(double) * n);
    return 1;
}

/* _solve_with: the bias point with one set of holds; ideal valves and switches flipped one
 * at a time (the one furthest beyond its tolerance) until every state agrees. */
static int solve_with(Ctx *c, double *x, const Op *o, Extra *e) {
    i64 max_rounds = 4 * c->n_ev + 4;
    for (i64 round = 0; round < max_rounds; round++) {
        int r = robust_newton(c, x, o, e);
        if (r < 0) return r;
        if (!c->n_ev) return 1;
        i64 worst = -1;
        double worst_s = 0.0;
        for (i64 k = 0; k < c->n_ev; k++) {
            double s = c->ev_switching(c, k, x);
            double tol = c->ev_tolerance(c, k, x);
            double m = tol > 1e-300 ? tol : 1e-300;
            if (s > tol && s / m > worst_s) { worst = k; worst_s = s / m; }
        }
        if (worst < 0) {
            /* consistent within the tolerances: a held comparison on its level still holds
             * what x = 0 gave it; set it to its own value at x (dcop._solve_with) */
            int changed = 0;
            for (i64 k = 0; k < c->n_ev; k++)
                if (c->ev_exact(c, k, x)) { c->ev_flip(c, k, x); changed = 1; }
            if (!changed) return 1;
            continue;
        }
        c->ev_flip(c, worst, x);
    }
    return ER_OP_VALVES;
}

/* operating_point: x (n, in: ignored, out: the solution) at time t. `dc_values`: sources
 * at their DC values (.OP, .DC); `first_*`: the .NODESET solve's holds, n_first < 0 when
 * there is none; `hold_*`: the final solve's. The devices' d/dt terms are off (c->dc). */
CS_EXPORT int ck_op(Ctx *c, double t, i64 itl1, i64 dc_values, const double *shunt,
                    const double *is_node, const double *gsteps, i64 n_gsteps,
                    const i64 *diag_pos, i64 n_first, const i64 *first_pos,
                    const double *first_vals, const double *first_rhs, i64 n_hold,
                    const i64 *hold_pos, const double *hold_vals, const double *hold_rhs,
                    double *x, double *work, i64 *stats) {
    Op o = {t, itl1, shunt, is_node, gsteps, n_gsteps, work, stats};
    Extra e = {shunt, diag_pos, 0, NULL, NULL, NULL};
    c->dc = 1;
    c->dc_values = dc_values;
    for (i64 i = 0; i < c->n; i++) x[i] = 0.0;
    int r = 1;
    if (n_first >= 0) {
        e.n_hold = n_first; e.hold_pos = first_pos; e.hold_vals = first_vals;
        e.hold_rhs = n_first ? first_rhs : NULL;
        r = solve_with(c, x, &o, &e);
    }
    if (r == 1) {
        e.n_hold = n_hold; e.hold_pos = hold_pos; e.hold_vals = hold_vals;
        e.hold_rhs = n_hold ? hold_rhs : NULL;
        r = solve_with(c, x, &o, &e);
    }
    c->dc = 0;
    c->dc_values = 0;
    c->source_scale = 1.0;
    return r == 1 ? 0 : r;
}

/* The states q at x after the devices' update at t (Transient._start: asm.update_time(t),
 * asm.states(x, None): nonlinear charges as last loaded). */
CS_EXPORT void ck_states(Ctx *c, double t, const double *x, double *q) {
    c->dev_update(c, t, t);
    states(c, x, NULL, q);
}

/* The linearisation at (x, t) for the small-signal analysis: G = dF/dx and C = P·dq/dx
 * (the charges' Jacobian mapped to their rows), in the pattern's layout (dense n·n or the
 * CSC data), so that (G + jωC)·x = b. Loads at x itself: no junction limiting. */
CS_EXPORT void ck_linearise(Ctx *c, const double *x, double t, double *G, double *Cq) {
    i64 nn = c->size;
    c->dev_update(c, t, t);
    base_matrix(c, 0.0);
    memcpy(G, c->J0, sizeof(double) * nn);
    memcpy(Cq, c->JS, sizeof(double) * nn);
    for (i64 k = 0; k < c->n_tvs_exp; k++) {
        i64 p = c->tvs_pos[k];
        if (p >= 0) Cq[p] += c->tvs_sign[k] * c->tvs[c->tvs_slot[k]];
    }
    if (c->n_nl) {
        int limited = 0;
        c->dev_init_newton(c, x);
        c->dev_load(c, x, t, &limited);
        for (i64 k = 0; k < c->n_nlg; k++) { i64 p = c->nlg_pos[k]; if (p >= 0) G[p] += c->nlg[k]; }
        for (i64 k = 0; k < c->n_nls_exp; k++) {
            i64 p = c->nls_pos[k];
            if (p >= 0) Cq[p] += c->nls_sign[k] * c->nls[c->nls_slot[k]];
        }
    }
}

/* ---- truncation error (Transient._lte_step_scalar) ---------------------------------- */
static double lte_step(Ctx *c, i64 order, double h, double t_new, const double *q0,
                       const double *qd_new) {
    static const double trap[2] = {0.5, 1.0 / 12.0}, gear[2] = {0.5, 2.0 / 9.0};
    double abstol = c->abstol, reltol = c->reltol, chgtol = c->chgtol, trtol = c->trtol;
    double coeff = (c->method == 0 ? trap : gear)[order - 1];
    i64 ns = c->ns;
    double t0 = t_new, t1 = c->hist_t[0], t2 = c->hist_t[1];
    const double *q1 = c->hist_q, *q2 = c->hist_q + ns, *q3 = c->hist_q + 2 * ns;
    double e01 = t0 - t1, e12 = t1 - t2, e02 = t0 - t2, e23 = 0, e13 = 0, e03 = 0;
    if (order == 2) { double t3 = c->hist_t[2]; e23 = t2 - t3; e13 = t1 - t3; e03 = t0 - t3; }
    double best = INFINITY;
    for (i64 k = 0; k < ns; k++) {
        double x0 = q0[k], x1 = q1[k], x2 = q2[k];
        double d0 = (x0 - x1) / e01, d1 = (x1 - x2) / e12, dd;
        if (order == 2) {
            double d2 = (x2 - q3[k]) / e23;
            dd = fabs(((d0 - d1) / e02 - (d1 - d2) / e13) / e03);
        } else
            dd = fabs((d0 - d1) / e02);
        double a = fabs(qd_new[k]), b = fabs(c->qdot[k]);
        double volttol = abstol + reltol * (a >= b ? a : b);
        a = fabs(x0); b = fabs(x1);
        double m = a >= b ? a : b;
        double chargetol = reltol * (m >= chgtol ? m : chgtol) / h;
        double tol = volttol >= chargetol ? volttol : chargetol;
        double den = coeff * dd;
        double d = trtol * tol / (abstol >= den ? abstol : den);
        if (d < best) best = d;
    }
    return order == 2 ? sqrt(best) : best;
}

/* ---- valve currents (Transient._flow_step, _accept_flows) --------------------------- */
static double flow_step(Ctx *c, double t_new, const double *xn, int landing) {
    double abstol = c->abstol, reltol = c->reltol, trtol = c->trtol;
    double best = INFINITY;
    double t0 = c->hist_t[0];
    for (i64 k = 0; k < c->n_fl; k++) {
        double v = 0.0;
        c->fl_act[k] = c->fl_value(c, k, xn, &v);
        c->fl_new[k] = v;
        if (!c->fl_act[k] || c->fl_valid[k] < 2 || landing) continue;
        double i0 = c->fl_hist[2 * k], i1 = c->fl_hist[2 * k + 1];
        double t1 = c->hist_t[1];
        double dd = fabs(((v - i0) / (t_new - t0) - (i0 - i1) / (t0 - t1)) / (t_new - t1));
        double a = fabs(v), m = c->fl_scale[k];
        double tol = abstol + reltol * (m >= a ? m : a);
        double den = FLOW_COEFF * dd;
        double lim = trtol * tol / (abstol >= den ? abstol : den);
        if (lim < best) best = lim;
    }
    return sqrt(best);
}

static void restart_flows(Ctx *c) {
    for (i64 k = 0; k < c->n_fl; k++)
        if (c->fl_valid[k] > 1) c->fl_valid[k] = 1;
}

static void accept_flows(Ctx *c) {
    for (i64 k = 0; k < c->n_fl; k++) {
        if (!c->fl_act[k]) continue;
        double v = c->fl_new[k];
        c->fl_hist[2 * k + 1] = c->fl_hist[2 * k];
        c->fl_hist[2 * k] = v;
        if (c->fl_valid[k] < 2) c->fl_valid[k]++;
        double a = fabs(v);
        if (a > c->fl_scale[k]) c->fl_scale[k] = a;
    }
}

/* ---- valve events (Transient._locate_event) ----------------------------------------- */
static int locate_event(Ctx *c, const double *xo, const double *xn, double *theta_out) {
    int found = 0;
    double best = 0.0;
    for (i64 k = 0; k < c->n_ev; k++) c->ev_hit[k] = 0;
    for (i64 k = 0; k < c->n_ev; k++) {
        double s_new = c->ev_switching(c, k, xn);
        double tol = c->ev_tolerance(c, k, xn);
        if (s_new <= tol) continue;
        double s_old = c->ev_switching(c, k, xo);
        double tol_old = c->ev_tolerance(c, k, xo);
        double theta;
        if (s_old >= -tol_old || s_old >= s_new) theta = 0.0;
        else { theta = -s_old / (s_new - s_old); if (theta > 1.0) theta = 1.0; }
        if (!found || theta < best - 1e-12) {
            for (i64 j = 0; j < k; j++) c->ev_hit[j] = 0;
            best = theta; found = 1; c->ev_hit[k] = 1;
        } else if (fabs(theta - best) <= 1e-12)
            c->ev_hit[k] = 1;
    }
    *theta_out = best;
    return found;
}

/* ---- the loop (Transient._run from its `while` on) ---------------------------------- */
static void coefficients(Ctx *c, i64 order, double h, double *alpha, double *beta) {
    i64 ns = c->ns;
    const double *qn = c->hist_q;
    if (order == 1 || c->method == 2) {
        *alpha = 1.0 / h;
        for (i64 k = 0; k < ns; k++) beta[k] = -qn[k] / h;
    } else if (c->method == 0) {
        *alpha = 2.0 / h;
        double f = -2.0 / h;
        for (i64 k = 0; k < ns; k++) beta[k] = f * qn[k] - c->qdot[k];
    } else {
        double h1 = c->hist_t[0] - c->hist_t[1];
        double a0 = (2 * h + h1) / (h * (h + h1)), a1 = -(h + h1) / (h * h1), a2 = h / (h1 * (h + h1));
        *alpha = a0;
        for (i64 k = 0; k < ns; k++) beta[k] = a1 * qn[k] + a2 * c->hist_q[ns + k];
    }
}

/* First breakpoint after t from the list, corners closer than ten minimum steps counting
 * as reached (Transient._next_breakpoint); 0 when the list must be refilled. */
static int next_breakpoint(Ctx *c, double t) {
    while (c->bp_i < c->n_bp
           && (c->bp[c->bp_i] <= t
               || (c->bp[c->bp_i] - t < 10 * c->hmin && c->bp[c->bp_i] < c->tstop)))
        c->bp_i++;
    i64 gone = 0; /* the delay corners (dbp, sorted) reached by the same rule */
    while (gone < c->n_dbp && (c->dbp[gone] <= t || c->dbp[gone] - t < 10 * c->hmin)) gone++;
    if (gone) {
        memmove(c->dbp, c->dbp + gone, sizeof(double) * (size_t)(c->n_dbp - gone));
        c->n_dbp -= gone;
    }
    double b;
    if (c->bp_i < c->n_bp) b = c->bp[c->bp_i];
    else if (c->bp_final) b = c->tstop;
    else return 0;
    if (c->n_dbp && c->dbp[0] < b) b = c->dbp[0];
    c->next_bp = b;
    return 1;
}

/* ---- delayed waves (transmission lines: circsim/devices/tline.py) -------------------
 * Each wave k is a linear functional of x (up to three terms dl_i/dl_c), recorded at every
 * accepted point into the ring dl_buf (rows of t and the n_dl waves, oldest at dl_head);
 * the device code interpolates it at t − TD (devlib.c, cs_delayed). Rows older than the
 * longest delay are dropped, keeping one before it; Python grows the ring and the corner
 * list when ck_run returns ST_NEED_MEM. A wave whose slope changes at the point before
 * the newest one by more than dl_rel·max(|slopes|) + dl_abs has a corner there, which
 * reaches the other port TD later: a breakpoint (ngspice's TRAaccept). */
static void add_delay_corner(Ctx *c, double b) {
    if (!(b > c->t + 10 * c->hmin) || b >= c->tstop) return;
    i64 i = c->n_dbp;
    while (i > 0 && c->dbp[i - 1] > b) i--;
    if (i > 0 && c->dbp[i - 1] == b) return;
    memmove(c->dbp + i + 1, c->dbp + i, sizeof(double) * (size_t)(c->n_dbp - i));
    c->dbp[i] = b;
    c->n_dbp++;
    if (b < c->next_bp) c->next_bp = b;
}

static double *dl_row(Ctx *c, i64 r) {
    return c->dl_buf + ((c->dl_head + r) % c->dl_cap) * (1 + c->n_dl);
}

static void dl_record(Ctx *c) {
    i64 w = 1 + c->n_dl;
    while (c->dl_count >= 2 && dl_row(c, 1)[0] <= c->t - c->dl_keep) {
        c->dl_head = (c->dl_head + 1) % c->dl_cap;
        c->dl_count--;
    }
    double *row = dl_row(c, c->dl_count);
    row[0] = c->t;
    for (i64 k = 0; k < c->n_dl; k++) {
        double v = 0.0;
        for (i64 j = 3 * k; j < 3 * k + 3; j++)
            if (c->dl_i[j] >= 0) v += c->dl_c[j] * c->x[c->dl_i[j]];
        row[1 + k] = v;
    }
    c->dl_count++;
    if (c->dl_count < 3) return;
    const double *r0 = dl_row(c, c->dl_count - 3), *r1 = dl_row(c, c->dl_count - 2);
    double h1 = r1[0] - r0[0], h2 = row[0] - r1[0];
    if (!(h1 > 0.0) || !(h2 > 0.0)) return;
    double hm = h1 >= h2 ? h1 : h2;
    for (i64 k = 1; k < w; k++) {
        double d1 = (row[k] - r1[k]) / h2, d0 = (r1[k] - r0[k]) / h1, dd = fabs(d1 - d0);
        double a = fabs(d1), b = fabs(d0);
        if (dd < c->dl_rel[k - 1] * (a >= b ? a : b) + c->dl_abs[k - 1]) continue;
        /* a corner the interpolation over one such step would miss by less than the
         * solution's own tolerance (|dslope|.h/4 against RELTOL.|w| + VNTOL) is not worth
         * a breakpoint: without this, weak reflections of reflections multiply them */
        a = fabs(r1[k]);
        if (0.25 * dd * hm < c->reltol * a + c->vntol) continue;
        add_delay_corner(c, r1[0] + c->dl_td[k - 1]);
    }
}

static void emit(Ctx *c, double *out) {
    c->causes[c->chunk_steps] = (uint8_t)c->cause;
    c->chunk_steps++;
    if (c->t < c->tstart) return;
    double *row = out + c->chunk_rows * (1 + c->nout);
    row[0] = c->t;
    for (i64 j = 0; j < c->nout; j++) {
        double v = c->o_c1[j] * c->x[c->o_i1[j]];
        v += c->o_c2[j] * c->x[c->o_i2[j]];
        row[1 + j] = v;
    }
    c->chunk_rows++;
}

/* Run until done, the chunk is full, a pause or the breakpoint list runs out. */
CS_EXPORT int ck_run(Ctx *c, double *out, i64 capacity) {
    i64 n = c->n, ns = c->ns;
    c->chunk_rows = 0;
    c->chunk_steps = 0;
    if (c->need_bp) {  /* the list was refilled: finish the breakpoint step */
        if (!next_breakpoint(c, c->t)) return ST_NEED_BP;
        c->need_bp = 0;
        double gap = c->next_bp - c->t, m = c->h_saved;
        if (gap < m) m = gap;
        if (c->tmax < m) m = c->tmax;
        if (0.1 * m < c->h) c->h = 0.1 * m;
        c->cause = C_BP;
        if (c->pause_each_step) return ST_PAUSE; /* the accepted step's pause, not yet had */
    }
    if (c->external_change) {
        c->external_change = 0;
        c->order = 1;
        restart_flows(c);
        if (!next_breakpoint(c, c->t)) { c->need_bp = 1; c->h = c->h_acc; return ST_NEED_BP; }
        double gap = c->next_bp - c->t, m = c->h_saved;
        if (gap < m) m = gap;
        if (c->tmax < m) m = c->tmax;
        c->h = c->h_acc < 0.1 * m ? c->h_acc : 0.1 * m;
        c->cause = C_BP;
    }
    double *beta = c->beta;
    if (c->n_dl && c->dl_count == 0) dl_record(c); /* the start point: the waves before it */
    while (c->t < c->tstop * (1 - 1e-15) - 1e-300) {
        /* room for this step's record and corners, before anything of the step is done */
        if (c->n_dl && (c->dl_count >= c->dl_cap || c->n_dbp + c->n_dl > c->dbp_cap))
            return ST_NEED_MEM;
        double t = c->t, h = c->h;
        if (h > c->dl_hmax) h = c->dl_hmax; /* t + h − TD is never past the last record */
        int hit_bp = 0;
        if (t + h >= c->next_bp - c->hmin) {
            c->h_saved = h;
            h = c->next_bp - t;
            hit_bp = 1;
            c->cause = c->next_bp < c->tstop ? C_BP : C_STOP;
        } else if (t + 2 * h > c->next_bp)
            h = 0.5 * (c->next_bp - t);
        if (h < c->hmin) { c->h = h; c->err_t = t; c->err_h = h; return ER_TSTEP; }
        double t_new = hit_bp ? c->next_bp : t + h;
        h = t_new - t;
        c->h = h;
        /* a landing step is evaluated at the corner's left limit (stepping.LEFT_LIMIT says why) */
        double t_dev = t_new;
        if (hit_bp) {
            double m = LEFT_LIMIT * fabs(t_new) + c->hmin, half = 0.5 * h;
            t_dev = t_new - (m < half ? m : half);
        }
        c->dev_update(c, t_new, t_dev);
        double alpha;
        coefficients(c, c->order, h, &alpha, beta);
        i64 iters = 0;
        int r;
        if (c->order == 2 && c->nhist >= 2 && c->have_xprev) {
            double ratio = h / (c->hist_t[0] - c->hist_t[1]);
            for (i64 i = 0; i < n; i++) c->xguess[i] = c->x[i] + (c->x[i] - c->xprev[i]) * ratio;
            r = newton(c, c->xguess, t_dev, alpha, beta, c->itl4, 1, c->x, &iters);
        } else
            r = newton(c, c->x, t_dev, alpha, beta, c->itl4, 2, NULL, &iters);
        c->newton_iterations += iters;
        if (r == ER_SINGULAR) { c->err_t = t_new; return ER_SINGULAR; }
        if (r == 0) {
            c->rejected_newton++;
            c->h = h / 8;
            c->order = 1;
            c->cause = C_NEWTON;
            if (c->h < c->hmin) { c->err_t = t_new; c->err_h = h; c->err_idx = c->worst; return ER_NEWTON; }
            continue;
        }
        double *xn = c->xnew;
        if (c->n_ev) {
            double theta;
            if (locate_event(c, c->x, xn, &theta)) {
                if (theta * h <= c->event_hmin) {
                    i64 nf = 0;
                    int opened = 0;
                    for (i64 k = 0; k < c->n_ev; k++)
                        if (c->ev_hit[k]) {
                            c->ev_flip(c, k, c->x);
                            nf++;
                            if (!opened) opened = c->ev_on(c, k);
                            if (c->fl_of_ev[k] >= 0) c->fl_valid[c->fl_of_ev[k]] = 0;
                        }
                    c->flips += nf;
                    c->flips_here += nf;
                    if (c->flips_here > c->max_flips * (c->n_ev > 1 ? c->n_ev : 1)) { c->err_t = t; return ER_CHATTER; }
                    c->order = 1;
                    double hs = c->h_saved < c->tmax ? c->h_saved : c->tmax;
                    int first = c->flips_here == nf;
                    double a = hs * (opened && first ? OPENING_STEP : RESTART_STEP);
                    double b = 10 * c->event_hmin;
                    c->h = a > b ? a : b;
                    c->cause = C_RESTART;
                    continue;
                }
                c->event_retries++;
                if (c->cause != C_EVENT) { c->h_saved = h; c->event_tries = 0; }
                c->event_tries++;
                if (c->event_tries > 2 && theta > 0.5) theta = 0.5;
                if (c->event_tries > 200) { c->err_t = t; return ER_LOCATE; }
                double a = theta * h, b = c->event_hmin * 0.5;
                c->h = a > b ? a : b;
                c->cause = C_EVENT;
                continue;
            }
        }
        double *q_new = c->q_new, *qd_new = c->qdot_new;
        states(c, xn, c->have_x_load ? c->x_load : NULL, q_new);
        for (i64 k = 0; k < ns; k++) qd_new[k] = alpha * q_new[k] + beta[k];
        double h_lte = INFINITY, h_order2 = 0.0;
        double h_flow = c->n_fl ? flow_step(c, t_new, xn, hit_bp) : INFINITY;
        if (c->nhist >= c->order + 1 && ns) h_lte = lte_step(c, c->order, h, t_new, q_new, qd_new);
        if (h_flow < h_lte) h_lte = h_flow;
        if (h_lte < 0.9 * h && !(h <= 2 * c->hmin)) {
            c->rejected_lte++;
            c->h = h_lte > c->hmin ? h_lte : c->hmin;
            c->cause = C_LTE;
            continue;
        }
        if (c->order == 1 && c->maxord >= 2 && c->nhist >= 3 && ns) {
            h_order2 = lte_step(c, 2, h, t_new, q_new, qd_new);
            if (h_flow < h_order2) h_order2 = h_flow;
        }
        /* accept */
        c->flips_here = 0;
        c->t = t = t_new;
        memcpy(c->xprev, c->x, sizeof(double) * n);
        c->have_xprev = 1;
        memcpy(c->x, xn, sizeof(double) * n);
        memcpy(c->qdot, qd_new, sizeof(double) * ns);
        memmove(c->hist_q + ns, c->hist_q, sizeof(double) * ns * 3);
        memcpy(c->hist_q, q_new, sizeof(double) * ns);
        c->hist_t[3] = c->hist_t[2]; c->hist_t[2] = c->hist_t[1]; c->hist_t[1] = c->hist_t[0];
        c->hist_t[0] = t;
        if (c->nhist < 4) c->nhist++;
        if (c->n_fl) accept_flows(c);
        if (c->n_dl) dl_record(c);
        c->steps++;
        emit(c, out);
        c->h_acc = h;
        /* next step */
        if (hit_bp) {
            c->order = 1;
            restart_flows(c);
            if (!next_breakpoint(c, t)) { c->need_bp = 1; return ST_NEED_BP; }
            double gap = c->next_bp - t, m = c->h_saved;
            if (gap < m) m = gap;
            if (c->tmax < m) m = c->tmax;
            c->h = h < 0.1 * m ? h : 0.1 * m;
            c->cause = C_BP;
        } else {
            double h_next = 2 * h < c->tmax ? 2 * h : c->tmax;
            c->cause = h_next == 2 * h ? C_GROW : C_TMAX;
            if (h_lte < h_next) { h_next = h_lte; c->cause = C_LTE; }
            if (h_order2 > 1.05 * h) {
                c->order = 2;
                double m = h_order2 < 2 * h ? h_order2 : 2 * h;
                h_next = m < c->tmax ? m : c->tmax;
            }
            c->h = h_next;
        }
        if (c->pause_each_step) return ST_PAUSE;
        if (c->chunk_steps >= capacity) return ST_FULL;
    }
    return ST_DONE;
}
