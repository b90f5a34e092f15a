/* Hand-written fixed-structure trapezoidal integrator: the step control (benchmark only).
 *
 * The speed-of-light reference of issue 12 (benchmarks/handwritten_ratio.py compiles and
 * runs it next to circsim's kernel). This header is the step loop, written for one model at
 * a time: the model file (lv_closed_loop.c, ventricle_bench.c) defines its sizes, its
 * parameter block and the functions below, then includes this file, so every call is
 * resolved at compile time and every array has a constant length. The rules are circsim's
 * (circsim/fast/engine.c ck_run, itself SPICE's): first step, TMAX, breakpoints at the
 * beat boundaries with order 1 and a tenth of the step after each, the divided-difference
 * truncation error of every state (CKTterr), order 2 when it allows 1.05x the step, Newton
 * failure divides the step by 8, the linear predictor at order 2 with first-iterate
 * acceptance, valve events located by secant (theta capped at 0.5 after two tries). Only
 * the structure is fixed: no matrix pattern, no slots, no generic assembly.
 *
 * The model provides (static):
 *   NX, NS, NOUT, N_EV                 unknowns, states, outputs, valves with events
 *   typedef struct Model               parameters (a field `period`: the beat, set by
 *                                      main) and per-run device memory
 *   model_params(Model *, argc, argv)  element values from the command line (after tstop)
 *   model_start(Model *, x, q)         the consistent start (UIC) and its states
 *   model_update(Model *, t)           per time point (the activation E(t))
 *   model_newton(Model *, x0, x_ref, t, alpha, beta, min_iter, itl, xnew, &iters)
 *                                      1 converged, 0 not (x_ref: limiting starts there)
 *   model_states(Model *, x, q)        charges / fluxes of the states
 *   model_ev_switching / _tolerance / _flip (Model *, k, x)   when N_EV > 0
 *   model_outputs(Model *, x, row)     NOUT values written for an accepted point
 * Include it twice: first at the top of the model file (headers and tolerances), then at
 * its end, after NX is defined and the model written (the loop and main).
 */
#ifndef TRAP_COMMON
#define TRAP_COMMON
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define RELTOL 1e-3
#define ABSTOL 1e-12
#define VNTOL 1e-6
#define CHGTOL 1e-14
#define TRTOL 7.0
#define ITL4 10
#define MAX_FLIPS 20
/* not fmax/fmin: those are libm calls here (NaN rules), the kernel uses ternaries too */
static inline double max2(double a, double b) { return a >= b ? a : b; }
static inline double min2(double a, double b) { return a <= b ? a : b; }
#ifndef M_E
#define M_E 2.7182818284590452354
#endif
#ifndef M_SQRT2
#define M_SQRT2 1.41421356237309504880
#endif
#elif defined(NX) && !defined(TRAP_LOOP)
#define TRAP_LOOP

typedef struct {
    double t, h, h_saved, h_acc, next_bp, tstop, tmax, hmin, event_hmin, period;
    int order, nhist, have_xprev, cause_event, event_tries, flips_here;
    double x[NX], xprev[NX], xnew[NX], xguess[NX];
    double qdot[NS], hist_q[4 * NS], hist_t[4], q_new[NS], qd_new[NS], beta[NS];
    int ev_hit[N_EV > 0 ? N_EV : 1];
    long steps, newton_iterations, rejected_newton, rejected_lte, event_retries, flips;
    double *out;
    long out_rows, out_cap;
} Run;

static double lte_step(const Run *r, int order, double h, double t_new) {
    static const double coeffs[2] = {0.5, 1.0 / 12.0};
    const double coeff = coeffs[order - 1];
    const double *q0 = r->q_new, *q1 = r->hist_q, *q2 = r->hist_q + NS, *q3 = r->hist_q + 2 * NS;
    const double t1 = r->hist_t[0], t2 = r->hist_t[1];
    const double e01 = t_new - t1, e12 = t1 - t2, e02 = t_new - t2;
    double e23 = 0, e13 = 0, e03 = 0;
    if (order == 2) { const double t3 = r->hist_t[2]; e23 = t2 - t3; e13 = t1 - t3; e03 = t_new - t3; }
    double best = INFINITY;
    for (int k = 0; k < NS; k++) {
        const double x0 = q0[k], x1 = q1[k], x2 = q2[k];
        const double d0 = (x0 - x1) / e01, d1 = (x1 - x2) / e12;
        double dd;
        if (order == 2) dd = fabs(((d0 - d1) / e02 - (d1 - (x2 - q3[k]) / e23) / e13) / e03);
        else dd = fabs((d0 - d1) / e02);
        const double volttol = ABSTOL + RELTOL * max2(fabs(r->qd_new[k]), fabs(r->qdot[k]));
        const double chargetol = RELTOL * max2(max2(fabs(x0), fabs(x1)), CHGTOL) / h;
        const double den = coeff * dd;
        const double d = TRTOL * max2(volttol, chargetol) / (ABSTOL >= den ? ABSTOL : den);
        if (d < best) best = d;
    }
    return order == 2 ? sqrt(best) : best;
}

#if N_EV > 0
static int locate_event(Model *m, Run *r, double *theta_out) {
    int found = 0;
    double best = 0.0;
    for (int k = 0; k < N_EV; k++) r->ev_hit[k] = 0;
    for (int k = 0; k < N_EV; k++) {
        const double s_new = model_ev_switching(m, k, r->xnew);
        const double tol = model_ev_tolerance(m, k, r->xnew);
        if (s_new <= tol) continue;
        const double s_old = model_ev_switching(m, k, r->x);
        const double tol_old = model_ev_tolerance(m, k, r->x);
        double theta;
        if (s_old >= -tol_old || s_old >= s_new) theta = 0.0;
        else { theta = -s_old / (s_new - s_old); if (theta > 1.0) theta = 1.0; }
        if (!found || theta < best - 1e-12) {
            for (int j = 0; j < k; j++) r->ev_hit[j] = 0;
            best = theta; found = 1; r->ev_hit[k] = 1;
        } else if (fabs(theta - best) <= 1e-12) r->ev_hit[k] = 1;
    }
    *theta_out = best;
    return found;
}
#endif

/* the breakpoints: the beat boundaries (the only corners of MOD(TIME, T)) and TSTOP */
static double next_breakpoint(const Run *r, double t) {
    double k = floor(t / r->period) + 1, bp = k * r->period;
    while (bp <= t || (bp - t < 10 * r->hmin && bp < r->tstop)) bp = (++k) * r->period;
    return bp < r->tstop ? bp : r->tstop;
}

static void after_breakpoint(Run *r, double h) {
    r->order = 1;
    r->next_bp = next_breakpoint(r, r->t);
    double m = min2(min2(r->next_bp - r->t, r->h_saved), r->tmax);
    r->h = h < 0.1 * m ? h : 0.1 * m;
}

static void emit(Model *m, Run *r) {
    if (r->out_rows >= r->out_cap) return;
    double *row = r->out + r->out_rows * (1 + NOUT);
    row[0] = r->t;
    model_outputs(m, r->x, row + 1);
    r->out_rows++;
}

/* 0 done, -1 timestep too small, -2 Newton failure, -3 chattering, -4 event location */
static int run(Model *m, Run *r) {
    double *beta = r->beta;
    while (r->t < r->tstop * (1 - 1e-15) - 1e-300) {
        const double t = r->t;
        double h = r->h;
        int hit_bp = 0;
        if (t + h >= r->next_bp - r->hmin) {
            r->h_saved = h; h = r->next_bp - t; hit_bp = 1; r->cause_event = 0;
        }
        else if (t + 2 * h > r->next_bp) h = 0.5 * (r->next_bp - t);
        if (h < r->hmin) return -1;
        const double t_new = hit_bp ? r->next_bp : t + h;
        h = t_new - t;
        r->h = h;
        model_update(m, t_new);
        double alpha;
        if (r->order == 1) {
            alpha = 1.0 / h;
            for (int k = 0; k < NS; k++) beta[k] = -r->hist_q[k] / h;
        } else {
            alpha = 2.0 / h;
            for (int k = 0; k < NS; k++) beta[k] = -2.0 / h * r->hist_q[k] - r->qdot[k];
        }
        long iters = 0;
        int ok;
        if (r->order == 2 && r->nhist >= 2 && r->have_xprev) {
            const double ratio = h / (r->hist_t[0] - r->hist_t[1]);
            for (int i = 0; i < NX; i++) r->xguess[i] = r->x[i] + (r->x[i] - r->xprev[i]) * ratio;
            ok = model_newton(m, r->xguess, r->x, t_new, alpha, beta, 1, ITL4, r->xnew, &iters);
        } else
            ok = model_newton(m, r->x, NULL, t_new, alpha, beta, 2, ITL4, r->xnew, &iters);
        r->newton_iterations += iters;
        if (!ok) {
            r->rejected_newton++;
            r->h = h / 8;
            r->order = 1;
            r->cause_event = 0;
            if (r->h < r->hmin) return -2;
            continue;
        }
#if N_EV > 0
        double theta;
        if (locate_event(m, r, &theta)) {
            if (theta * h <= r->event_hmin) {
                int nf = 0;
                for (int k = 0; k < N_EV; k++)
                    if (r->ev_hit[k]) { model_ev_flip(m, k); nf++; }
                r->flips += nf;
                r->flips_here += nf;
                if (r->flips_here > MAX_FLIPS * (N_EV > 1 ? N_EV : 1)) return -3;
                r->order = 1;
                r->h = max2(min2(r->h_saved, r->tmax) * 0.1, 10 * r->event_hmin);
                r->cause_event = 0;
                continue;
            }
            r->event_retries++;
            if (!r->cause_event) { r->h_saved = h; r->event_tries = 0; }
            r->event_tries++;
            if (r->event_tries > 2 && theta > 0.5) theta = 0.5;
            if (r->event_tries > 200) return -4;
            r->h = max2(theta * h, r->event_hmin * 0.5);
            r->cause_event = 1;
            continue;
        }
#endif
        r->cause_event = 0;
        model_states(m, r->xnew, r->q_new);
        for (int k = 0; k < NS; k++) r->qd_new[k] = alpha * r->q_new[k] + beta[k];
        double h_lte = INFINITY, h_order2 = 0.0;
        if (r->nhist >= r->order + 1) {
            h_lte = lte_step(r, r->order, h, t_new);
            if (h_lte < 0.9 * h && !(h <= 2 * r->hmin)) {
                r->rejected_lte++;
                r->h = h_lte > r->hmin ? h_lte : r->hmin;
                continue;
            }
            if (r->order == 1 && r->nhist >= 3) h_order2 = lte_step(r, 2, h, t_new);
        }
        /* accept */
        r->flips_here = 0;
        r->t = t_new;
        memcpy(r->xprev, r->x, sizeof r->x);
        r->have_xprev = 1;
        memcpy(r->x, r->xnew, sizeof r->x);
        memcpy(r->qdot, r->qd_new, sizeof r->qdot);
        memmove(r->hist_q + NS, r->hist_q, sizeof(double) * NS * 3);
        memcpy(r->hist_q, r->q_new, sizeof r->q_new);
        r->hist_t[3] = r->hist_t[2]; r->hist_t[2] = r->hist_t[1]; r->hist_t[1] = r->hist_t[0];
        r->hist_t[0] = t_new;
        if (r->nhist < 4) r->nhist++;
        r->steps++;
        emit(m, r);
        r->h_acc = h;
        if (hit_bp) after_breakpoint(r, h);
        else {
            double h_next = 2 * h < r->tmax ? 2 * h : r->tmax;
            if (h_lte < h_next) h_next = h_lte;
            if (h_order2 > 1.05 * h) {
                r->order = 2;
                h_next = min2(min2(h_order2, 2 * h), r->tmax);
            }
            r->h = h_next;
        }
    }
    return 0;
}

static double clock_s(clockid_t id) {
    struct timespec ts;
    clock_gettime(id, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static int cmp_double(const void *a, const void *b) {
    const double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

/* usage: PROG OUT.bin REPEATS TSTOP TSTEP PERIOD <model parameters...>
 * Runs REPEATS times (each from the start), prints one line of key=value statistics (the
 * loop's median and smallest wall and thread-CPU times, the steps...) and writes the last run's accepted points to OUT.bin
 * (rows of 1 + NOUT doubles: t, then model_outputs). */
int main(int argc, char **argv) {
    if (argc < 6) { fprintf(stderr, "usage: %s OUT.bin REPEATS TSTOP TSTEP PERIOD PARAMS...\n", argv[0]); return 2; }
    const char *out_path = argv[1];
    const int repeats = atoi(argv[2]);
    const double tstop = atof(argv[3]), tstep = atof(argv[4]), period = atof(argv[5]);
    static Model model;
    static Run r;
    const long cap = (long)(20 * tstop / tstep) + 100000;
    double *out = malloc(sizeof(double) * (size_t)cap * (1 + NOUT));
    /* wall time, and the thread's CPU time (without the time other processes had the CPU:
     * this machine is shared) */
    double *times = malloc(sizeof(double) * (size_t)(repeats > 0 ? repeats : 1));
    double *cpu = malloc(sizeof(double) * (size_t)(repeats > 0 ? repeats : 1));
    if (!out || !times || !cpu) return 3;
    int status = 0;
    for (int rep = 0; rep < repeats; rep++) {
        if (model_params(&model, argc - 6, argv + 6) != 0) { fprintf(stderr, "bad parameters\n"); return 2; }
        model.period = period;
        memset(&r, 0, sizeof r);
        r.out = out;
        r.out_cap = cap;
        r.tstop = tstop;
        r.period = period;
        r.tmax = min2(tstep, tstop / 50); /* .TRAN TSTEP TSTOP, no TMAX: ngspice's rule */
        r.hmin = 1e-11 * r.tmax;
        r.event_hmin = max2(r.hmin, 1e-9 * r.tmax);
        model_start(&model, r.x, r.hist_q);
        r.nhist = 1;
        r.order = 1;
        emit(&model, &r); /* the t = 0 point */
        /* ngspice's first step: min(TSTOP/100, TSTEP)/10, cut as after a breakpoint, /10 */
        double h = min2(tstop / 100, tstep) / 10;
        r.next_bp = next_breakpoint(&r, 0.0);
        r.h_saved = h;
        r.h = max2(min2(h, 0.1 * r.next_bp) / 10, r.hmin);
        const double t0 = clock_s(CLOCK_MONOTONIC), c0 = clock_s(CLOCK_THREAD_CPUTIME_ID);
        status = run(&model, &r);
        cpu[rep] = clock_s(CLOCK_THREAD_CPUTIME_ID) - c0;
        times[rep] = clock_s(CLOCK_MONOTONIC) - t0;
        if (status != 0) break;
    }
    qsort(times, (size_t)repeats, sizeof(double), cmp_double);
    qsort(cpu, (size_t)repeats, sizeof(double), cmp_double);
    printf("status=%d steps=%ld newton=%ld rejected_newton=%ld rejected_lte=%ld "
           "event_retries=%ld flips=%ld loop_s_median=%.9g loop_s_min=%.9g "
           "cpu_s_median=%.9g cpu_s_min=%.9g repeats=%d\n",
           status, r.steps, r.newton_iterations, r.rejected_newton, r.rejected_lte,
           r.event_retries, r.flips, times[repeats / 2], times[0], cpu[repeats / 2], cpu[0],
           repeats);
    FILE *f = fopen(out_path, "wb");
    if (!f) return 4;
    fwrite(out, sizeof(double) * (1 + NOUT), (size_t)r.out_rows, f);
    fclose(f);
    free(out);
    free(times);
    free(cpu);
    return status == 0 ? 0 : 1;
}
#endif
