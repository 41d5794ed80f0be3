/* eplab's compiled core: the contract between a system's kernels and the drivers that run them.
 *
 * One translation unit holds one (system, method): eplab.codegen writes it, and
 * `eplab kernels show MODEL METHOD` prints it. It defines EPLAB_DIM (the state's size, 2 d)
 * and EPLAB_DEGREES (d), includes this header, defines the method's kernels as static inline
 * functions, says which kinds of kernel it has (EPLAB_HAS_...), and includes drivers.c. So the
 * compiler inlines the kernels into each driver's loop, and the library's exports are the
 * entry points of drivers.c that its kernels make. Plain C99.
 *
 * A state s is double[EPLAB_DIM] laid out (q..., p...); c is the coefficient vector (the
 * parameters' values, then the constants derived from them). The kernels:
 *
 *   double energy(const double *s, const double *c)                      H(s)
 *   void field(const double *s, const double *c, double *f)             Hamilton's equations
 *   void field_tangent(const double *s, const double *v, const double *c, double *out)   Df(s) v
 *   void surface(const double *s, const double *c, double *g)            g, dg/dt: signed so
 *                                                                         that crossings go up
 *   void fill_table(eplab_row *table, const eplab_flow *flows, int64_t rows, double h,
 *                   const double *c)                                      a flow table at step h
 *   void step(double *s, double h, const eplab_row *table, int64_t rows, const double *c)
 *                                                                         one step, in place
 *   void output(double *s, double h, const eplab_row *post, int64_t rows, const double *c)
 *                                   the state as a run reads it (a processed method's P^-1)
 *   void tangent_step(double *s, double *v, double h, const eplab_row *table, int64_t rows,
 *                     const double *c)                  the step and its tangent map on v
 *   EPLAB_HAS_BLOCK: step_block(W, m, h, table, rows, c) and tangent_step_block(W, U, m, ...)
 *                    the step on m orbits at once, the columns of W (EPLAB_DIM rows of m)
 *   EPLAB_HAS_PAIR:  pair(s, h, c, new, err) and tangent_pair(s, v, h, c, new, w, err)
 *                    an embedded pair's step and its error estimate
 *   EPLAB_HAS_TAYLOR: taylor(s, W, c) -> h, taylor_block(S, W, c, h) on EPLAB_LANES orbits,
 *                    tangent_taylor(s, v, order, W, c) -> h: the series' coefficients in W
 *                    and the step they allow
 */
#ifndef EPLAB_H
#define EPLAB_H

#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* an orbit's status */
enum { EPLAB_RUNNING = 0, EPLAB_NONFINITE = 1, EPLAB_STEP_UNDERFLOW = 2 };
/* what a run folds into its envelope at every step: nothing, H - H(0), or q[0] against its
 * degree of freedom's linear oscillation (the error on a normal mode) */
enum { EPLAB_UNWATCHED = 0, EPLAB_ENERGY = 1, EPLAB_MODE = 2 };
/* orbits in a block of Taylor's method: two AVX2 vectors of doubles */
#define EPLAB_LANES 8
/* |g| at which a crossing counts as located on a method's own partial steps (far inside any
 * method's error); on a Taylor series the search goes on to round-off */
#define EPLAB_STEP_TOLERANCE 1e-13

/* a composition's flow, as data: the part of the splitting and its fraction of the step */
typedef struct {
    int64_t part;
    double fraction;
} eplab_flow;

/* a row of a flow table at step h: the part, its time, and for a rotation the three shears of
 * each degree of freedom's turn (eplab_shears) */
typedef struct {
    int64_t part;
    double time;
    double tan_half[EPLAB_DEGREES], sine[EPLAB_DEGREES], sign[EPLAB_DEGREES];
} eplab_row;

/* one orbit's record: its status, counters, adaptive clock and watch (eplab.orbits.ORBIT) */
typedef struct {
    int64_t status, accepted, rejected, samples, crossings, returns, tail;
    double t, compensation, h;     /* an adaptive orbit's clock: time, its compensation, next step */
    double h_min, h_max, failed_at;
    double h0, bin_width, tail_from; /* the watch: H(0), the envelope's bin, where the tail starts */
    double mode_cos, mode_sin;     /* q[0]'s linear oscillation, for EPLAB_MODE */
} eplab_orbit;

/* an embedded pair's step-size controller */
typedef struct {
    double rtol, atol, h_min, h_max, safety, factor_min, factor_max, exponent;
} eplab_control;

/* a tangent vector's growth, folded in step by step (eplab_folded) */
typedef struct {
    double log_growth, weighted, megno_sum, fli;
} eplab_growth;

/* a run's constants: how it steps */
typedef struct {
    const double *c;           /* the coefficients */
    const eplab_flow *flows;   /* the method's flows, for partial steps (n_flows of them) */
    int64_t n_flows;
    const eplab_row *table;    /* the flow table at h */
    int64_t n_table;
    const eplab_row *post;     /* the flow table states pass through as they are read */
    int64_t n_post;
    double h;                  /* a fixed step */
    eplab_control control;     /* an adaptive one's controller */
    int64_t watch;             /* EPLAB_UNWATCHED, EPLAB_ENERGY or EPLAB_MODE */
    double omega;              /* the mode's angular frequency */
    int64_t order;             /* a Taylor series' order */
} eplab_run;

/* what a run observes, apart from how it steps */
typedef struct {
    double *X;                 /* (n, EPLAB_DIM): where each orbit is */
    eplab_orbit *orbit;        /* one record an orbit */
    const double *sample_t;    /* the times to sample at, sorted */
    int64_t n_samples;
    double *sampled;           /* (n, n_samples, EPLAB_DIM) */
    double *crossings;         /* (n, capacity, 1 + EPLAB_DIM): rows (t, state) of the section */
    int64_t capacity;
    double *envelope;          /* (n, bins, 2): min and max of the watched value per time bin */
    int64_t bins;
    double *tail;              /* (n, tail_rows, EPLAB_DIM + 2): (t, state, value) of every step */
    int64_t tail_rows;
} eplab_buffers;

/* tangent vectors, one an orbit, and their growth */
typedef struct {
    double *V;                 /* (n, EPLAB_DIM) */
    eplab_growth *growth;
} eplab_tangents;

/* min and max as Python's: the first argument unless the second is strictly beyond it, so a
 * NaN in the second place is passed over (an envelope keeps its finite bounds) */
static inline double eplab_min(double a, double b) { return b < a ? b : a; }
static inline double eplab_max(double a, double b) { return b > a ? b : a; }

/* A rotation by `angle` as three shears: (tan(a/2), sin a) and the sign of a rotation by k pi.
 * Each shear has determinant one whatever its rounded coefficient, so the oscillators' energy
 * is not scaled by a fixed factor every step (with the rounded cosine and sine it would drift
 * by 1.5e-16 per SI step at dt = 0.01 on the elastic pendulum). */
static inline void eplab_shears(double angle, double *tan_half, double *sine, double *sign) {
    const double pi = 3.14159265358979323846;
    double k = floor(angle / pi + 0.5); /* the rest lies in [-pi/2, pi/2]: |tan(a/2)| <= 0.42 */
    double t = tan(0.5 * (angle - k * pi));
    *tan_half = t;
    *sine = 2.0 * t / (1.0 + t * t);
    *sign = fmod(k, 2.0) == 0.0 ? 1.0 : -1.0;
}

/* (q, p) -> (cos q + sin p, cos p - sin q), clockwise as the oscillator's flow turns */
static inline void eplab_rotate(double *q, double *p, double tan_half, double sine, double sign) {
    double x = *q + tan_half * *p;
    double y = *p - sine * x;
    x = x + tan_half * y;
    if (sign < 0.0) { /* a negation, not a multiply: it stays off the dependency chain */
        x = -x;
        y = -y;
    }
    *q = x;
    *p = y;
}

#endif
