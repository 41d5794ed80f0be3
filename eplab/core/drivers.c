/* The drivers, written once: every entry point of a system's library, on the kernels of
 * eplab.h that the translation unit including this file defined before it.
 *
 * What a run observes (samples, crossings of the section, the watch's envelope and tail) is
 * kept apart from how it steps: each driver steps, and hands each step to observe_step (or
 * its parts), which folds it into the buffers. Serial, with no callback into Python: eplab.engine
 * runs blocks of orbits on threads, one per core, and a stop lands between its calls.
 *
 * Entry points: orbits lo..hi-1 of the buffers, each call continuing where the last one left
 * them (a fixed-step orbit from its record's step count, an adaptive one from its clock). A
 * library holds the entries of one use, EPLAB_USE_ORBITS, _ENSEMBLES (blocks of orbits, SIMD
 * over them), _RETURNS (the section map's) or _TANGENTS, so that a run compiles only what it
 * calls; every library has the system's own kernels (energies, fields, the watch) and the
 * flow table.
 */
#define D EPLAB_DIM

/* ------------------------------------------------------------------ small helpers */

static inline int finite_state(const double *s) { /* one test of their sum */
    double total = 0.0;
    for (int q = 0; q < D; q++) total += s[q];
    return isfinite(total);
}

static inline void copy_state(double *to, const double *from) {
    for (int q = 0; q < D; q++) to[q] = from[q];
}

static inline void load_column(double *s, const double *W, int64_t m, int64_t i) {
    for (int q = 0; q < D; q++) s[q] = W[q * m + i];
}

static inline void store_column(double *W, int64_t m, int64_t i, const double *s) {
    for (int q = 0; q < D; q++) W[q * m + i] = s[q];
}


/* The cubic through (0, z0) and (1, z1) with slopes m0, m1, at u. */
static inline double hermite(double z0, double m0, double z1, double m1, double u) {
    double u2 = u * u, u3 = u2 * u;
    return z0 * (2 * u3 - 3 * u2 + 1) + m0 * (u3 - 2 * u2 + u) + z1 * (3 * u2 - 2 * u3) + m1 * (u3 - u2);
}

/* ------------------------------------------------------------------ an embedded pair's step control */

/* The step to try from t: the controller's, or the one that lands on target if it would reach it. */
static inline double trial(const eplab_control *control, double h, double t, double target, int *landing) {
    double h_try = eplab_min(h, control->h_max);
    *landing = t + h_try >= target - 1e-12 * fabs(target);
    return *landing ? target - t : h_try;
}

/* The largest error component over its tolerance atol + rtol |y|; a NaN is the largest. */
static inline double error_norm(const eplab_control *control, const double *s, const double *new, const double *err) {
    double norm = 0.0;
    for (int q = 0; q < D; q++) {
        double e = fabs(err[q]) / (control->atol + control->rtol * eplab_max(fabs(s[q]), fabs(new[q])));
        if (!(e <= norm)) norm = e;
    }
    return norm;
}

static inline double grown(const eplab_control *control, double norm) {
    return norm == 0.0 ? control->factor_max : eplab_min(control->factor_max, control->safety * pow(norm, -control->exponent));
}

/* The next step after a rejected one; the status set when it falls below h_min. */
static inline double rejected(const eplab_control *control, double norm, const double *new, double h_try, double t,
                              eplab_orbit *record) {
    record->rejected += 1;
    double factor = control->factor_min; /* a step that left finite values shrinks the most */
    if (isfinite(norm) && finite_state(new)) factor = eplab_max(factor, control->safety * pow(norm, -control->exponent));
    double h = h_try * factor;
    if (h < control->h_min) {
        record->status = finite_state(new) ? EPLAB_STEP_UNDERFLOW : EPLAB_NONFINITE;
        record->failed_at = t;
    }
    return h;
}

/* Time after an accepted step: a compensated sum, or the target it landed on. */
static inline void accepted(double *t, double *comp, double h_try, double target, int landing, eplab_orbit *record) {
    if (landing) {
        *t = target;
        *comp = 0.0;
    } else {
        double y = h_try - *comp;
        double tn = *t + y;
        *comp = (tn - *t) - y;
        *t = tn;
        if (record->accepted > 0) { /* the first step is the starting guess, not the controller's */
            record->h_min = eplab_min(record->h_min, h_try);
            record->h_max = eplab_max(record->h_max, h_try);
        }
    }
    record->accepted += 1;
}

/* An embedded pair's verdict on the trial step h_try from s to new: whether it is accepted,
 * and in *h the step to try next. A rejected step shrinks; an accepted one grows, unless it
 * was cut short to land on a target, when the controller's step is kept. */
static inline int controlled(const eplab_control *control, const double *s, const double *new, const double *err,
                             double *h, double h_try, int landing, double t, eplab_orbit *record) {
    double norm = error_norm(control, s, new, err);
    if (!(norm <= 1.0 && finite_state(new))) {
        *h = rejected(control, norm, new, h_try, t, record);
        return 0;
    }
    if (!landing) *h = h_try * grown(control, norm);
    return 1;
}

/* ------------------------------------------------------------------ what a run observes */

/* Fold orbit i's watched value at time t into its min/max envelope; from tail_from on, keep
 * the row (t, state, value) in its tail while there is room. */
static inline void watched(const eplab_run *run, eplab_buffers *buf, int64_t i, double t, const double *s) {
    eplab_orbit *record = &buf->orbit[i];
    double v;
    if (run->watch == EPLAB_ENERGY)
        v = energy(s, run->c) - record->h0;
    else
        v = s[0] - (cos(run->omega * t) * record->mode_cos + sin(run->omega * t) * record->mode_sin);
    int64_t b = (int64_t)(t / record->bin_width);
    if (b > buf->bins - 1) b = buf->bins - 1;
    double *bin = buf->envelope + 2 * (i * buf->bins + b);
    bin[0] = eplab_min(bin[0], v);
    bin[1] = eplab_max(bin[1], v);
    int64_t n = record->tail;
    if (t >= record->tail_from && n < buf->tail_rows) {
        double *row = buf->tail + (i * buf->tail_rows + n) * (D + 2);
        row[0] = t;
        for (int q = 0; q < D; q++) row[q + 1] = s[q];
        row[D + 1] = v;
        record->tail = n + 1;
    }
}

/* The crossing (t, y) as orbit i's next crossing row, while there is room. */
static inline void keep(eplab_buffers *buf, int64_t i, double t, const double *y) {
    eplab_orbit *record = &buf->orbit[i];
    int64_t n = record->crossings;
    if (n < buf->capacity) {
        double *row = buf->crossings + (i * buf->capacity + n) * (1 + D);
        row[0] = t;
        for (int q = 0; q < D; q++) row[q + 1] = y[q];
        record->crossings = n + 1;
    }
}

/* Keep s as orbit i's next sample if a step has just landed on its time. */
static inline void landed(eplab_buffers *buf, int64_t i, double t, const double *s) {
    eplab_orbit *record = &buf->orbit[i];
    int64_t k = record->samples;
    if (k < buf->n_samples && t == buf->sample_t[k]) {
        copy_state(buf->sampled + (i * buf->n_samples + k) * D, s);
        record->samples = k + 1;
    }
}

/* Where a step of an orbit that picks its steps must land next: its next sample time, or t_end. */
static inline double landing_target(const eplab_buffers *buf, int64_t i, double t_end) {
    int64_t k = buf->orbit[i].samples;
    return k < buf->n_samples ? eplab_min(t_end, buf->sample_t[k]) : t_end;
}

/* ------------------------------------------------------------------ the section g = 0, going up */

/* A step from s of length tau, the way the method itself would take it between grid points:
 * a partial step, or its series summed there. */
typedef void (*partial_step)(const void *context, const double *s, double tau, double *out);

/* Whether a step with the section's (g, dg/dt) = g0 at its start and g1 at its end can hold an
 * upward crossing (decided without a partial step). */
static inline int crosses_up(const double *g0, const double *g1) {
    return g0[0] < 0.0 && (g1[0] >= 0.0 || (g0[1] > 0.0 && g1[1] < 0.0));
}

/* tau where the method's own step from s meets g = 0 going up within (0, h], its state in y;
 * or -1. A sign change of g brackets it; without one, g may have risen through 0 and fallen
 * back within the step, which the Hermite cubic of g and dg/dt at both ends tells, and its
 * peak brackets it. Then Newton steps on tau with dg/dtau, bisection where they leave the
 * bracket, each evaluation a partial step, until |g| <= tolerance or Newton's correction falls
 * to round-off. */
static inline double crossing(partial_step advance, const void *context, const double *s, const double *new, double h,
                              const double *c, double tolerance, double *y) {
    double e0[2], e1[2];
    surface(s, c, e0);
    surface(new, c, e1);
    double g0 = e0[0], r0 = e0[1], g1 = e1[0], r1 = e1[1];
    double a = 0.0, b = h;
    if (!(g0 < 0.0 && 0.0 <= g1)) {
        if (!(g0 < 0.0 && g1 < 0.0 && r0 > 0.0 && r1 < 0.0)) return -1.0;
        double m0 = r0 * h, m1 = r1 * h;
        double qa = 6.0 * g0 + 3.0 * m0 - 6.0 * g1 + 3.0 * m1;
        double qb = -6.0 * g0 - 4.0 * m0 + 6.0 * g1 - 2.0 * m1;
        double u;
        if (qa == 0.0) {
            u = -m0 / qb;
        } else {
            double root = sqrt(eplab_max(qb * qb - 4.0 * qa * m0, 0.0));
            u = (-qb - root) / (2.0 * qa);
            if (!(0.0 < u && u < 1.0)) u = (-qb + root) / (2.0 * qa);
        }
        if (hermite(g0, m0, g1, m1, u) <= 0.0) return -1.0;
        double peak[D];
        advance(context, s, u * h, peak);
        surface(peak, c, e1);
        g1 = e1[0];
        if (g1 < 0.0) return -1.0;
        b = u * h;
    }
    double tau = g0 * b / (g0 - g1);
    copy_state(y, new);
    for (int k = 0; k < 60; k++) {
        double e[2];
        advance(context, s, tau, y);
        surface(y, c, e);
        double g = e[0], r = e[1];
        if (fabs(g) <= tolerance || b - a <= 4e-16 * h) break;
        if (g < 0.0)
            a = tau;
        else
            b = tau;
        double newton = r > 0.0 ? tau - g / r : -1.0;
        if (fabs(newton - tau) <= 4e-16 * h) break;
        tau = (a < newton && newton < b) ? newton : 0.5 * (a + b);
    }
    return tau;
}

/* Orbit i's upward crossing in the step from s (at time t) to new, which crosses_up says may
 * cross, kept if there is one and room; whether there was one. */
static inline int located(partial_step advance, const void *context, const eplab_run *run, eplab_buffers *buf, int64_t i,
                          double t, const double *s, const double *new, double h, double tolerance) {
    double y[D];
    double tau = crossing(advance, context, s, new, h, run->c, tolerance, y);
    if (tau < 0.0) return 0;
    keep(buf, i, t + tau, y);
    return 1;
}

/* located, for a step not yet tested by crosses_up */
static inline void kept(partial_step advance, const void *context, const eplab_run *run, eplab_buffers *buf, int64_t i,
                        double t, const double *s, const double *new, double h, double tolerance) {
    double g0[2], g1[2];
    surface(s, run->c, g0);
    surface(new, run->c, g1);
    if (crosses_up(g0, g1)) located(advance, context, run, buf, i, t, s, new, h, tolerance);
}

/* ------------------------------------------------------------------ tangent vectors */

/* A tangent vector's growth after a step of h to time t over which |v|^2 grew by n2:
 * L = ln |v| / |v_0| (log_growth), S = sum_k t_k (L_k - L_(k-1)) (weighted), the integral of
 * MEGNO's Y = 2 S / t over the steps (megno_sum), max_k L_k (fli). */
static inline void folded(eplab_growth *g, double n2, double t, double h) {
    double step = 0.5 * log(n2);
    g->log_growth += step;
    g->weighted += t * step;
    g->megno_sum += 2.0 * g->weighted / t * h;
    g->fli = eplab_max(g->fli, g->log_growth);
}

/* w at unit length into v; |w|^2, for its growth. A value that is not finite stays so, and
 * Python reads it off. */
static inline double renormalised(double *v, const double *w) {
    double n2 = 0.0;
    for (int q = 0; q < D; q++) n2 += w[q] * w[q];
    double r = 1.0 / sqrt(n2);
    for (int q = 0; q < D; q++) v[q] = w[q] * r;
    return n2;
}

/* An accepted step of an orbit and its tangent vector, to time t by a step of h: the state to
 * new, the vector w renormalised into v, its growth folded in. */
static inline void tangent_accepted(double *s, double *v, const double *new, const double *w, eplab_growth *g, double t,
                                    double h) {
    double n2 = renormalised(v, w);
    copy_state(s, new);
    folded(g, n2, t, h);
}

/* Orbit i's state s, tangent vector v and growth g back into the buffers. */
static inline void tangent_stored(eplab_buffers *buf, eplab_tangents *tangents, int64_t i, const double *s,
                                  const double *v, const eplab_growth *g) {
    copy_state(buf->X + i * D, s);
    copy_state(tangents->V + i * D, v);
    tangents->growth[i] = *g;
}

/* ------------------------------------------------------------------ the system's own kernels */

/* the structs' sizes and some offsets, for eplab.orbits to check its mirrors against */
void eplab_layout(int64_t *out) {
    const int64_t layout[] = {
        sizeof(eplab_flow), sizeof(eplab_row), sizeof(eplab_orbit), sizeof(eplab_control), sizeof(eplab_growth),
        sizeof(eplab_run), sizeof(eplab_buffers), sizeof(eplab_tangents),
        offsetof(eplab_row, sign), offsetof(eplab_orbit, mode_sin), offsetof(eplab_run, control),
        offsetof(eplab_run, order), offsetof(eplab_buffers, tail_rows),
    };
    for (size_t k = 0; k < sizeof layout / sizeof layout[0]; k++) out[k] = layout[k];
}

void eplab_energies(const double *X, int64_t n, const double *c, double *out) {
    for (int64_t i = 0; i < n; i++) out[i] = energy(X + i * D, c);
}

void eplab_fields(const double *X, int64_t n, const double *c, double *out) {
    for (int64_t i = 0; i < n; i++) field(X + i * D, c, out + i * D);
}

/* the watch at each (t[k], X[k]) of orbit 0: a trajectory computed elsewhere (scipy's) */
void eplab_watched_rows(const double *t, const double *X, int64_t n, const eplab_run *run, eplab_buffers *buf) {
    for (int64_t k = 0; k < n; k++) watched(run, buf, 0, t[k], X + k * D);
}

#ifdef EPLAB_HAS_STEP

void eplab_flow_table(eplab_row *table, const eplab_flow *flows, int64_t rows, double h, const double *c) {
    fill_table(table, flows, rows, h, c);
}

static inline eplab_row *scratch_table(const eplab_run *run) {
    return malloc((size_t)(run->n_flows > 0 ? run->n_flows : 1) * sizeof(eplab_row));
}

/* a method's own step of length tau, its flow table filled for tau in scratch */
typedef struct {
    const eplab_run *run;
    eplab_row *scratch;
} stepping;

static inline void stepped(const void *context, const double *s, double tau, double *out) {
    const stepping *m = context;
    fill_table(m->scratch, m->run->flows, m->run->n_flows, tau, m->run->c);
    copy_state(out, s);
    step(out, tau, m->scratch, m->run->n_flows, m->run->c);
}

#ifdef EPLAB_USE_ORBITS

/* every row of X through the flows of `table` at step h, in place (a processor's, once) */
void eplab_flowed(double *X, int64_t n, const eplab_row *table, int64_t rows, double h, const double *c) {
    for (int64_t i = 0; i < n; i++) output(X + i * D, h, table, rows, c);
}

/* one step of h from s, in place, on a flow table at h */
void eplab_step(double *s, double h, const eplab_row *table, int64_t rows, const double *c) {
    step(s, h, table, rows, c);
}

/* ------------------------------------------------------------------ fixed steps */

/* Orbit i from its step record.accepted to n1 at t = n h: samples by partial steps from the
 * grid point before them; the section's crossings if the buffers have room for them. */
static inline void fixed_orbit(int64_t i, int64_t n1, const eplab_run *run, eplab_buffers *buf, eplab_row *scratch) {
    eplab_orbit *record = &buf->orbit[i];
    const stepping own = {run, scratch};
    double s[D], new[D], y[D];
    copy_state(s, buf->X + i * D);
    int64_t k = record->samples;
    double next_sample = k < buf->n_samples ? buf->sample_t[k] : INFINITY;
    const int sectioning = buf->capacity > 0;
    const double h = run->h;
    for (int64_t n = record->accepted; n < n1; n++) {
        double t = n * h;
        while (next_sample < t + h * (1.0 - 1e-9)) {
            double tau = next_sample - t;
            if (tau > 1e-9 * h)
                stepped(&own, s, tau, y);
            else
                copy_state(y, s);
            output(y, h, run->post, run->n_post, run->c);
            copy_state(buf->sampled + (i * buf->n_samples + k) * D, y);
            k += 1;
            next_sample = k < buf->n_samples ? buf->sample_t[k] : INFINITY;
        }
        copy_state(new, s);
        step(new, h, run->table, run->n_table, run->c);
        if (!finite_state(new)) {
            record->status = EPLAB_NONFINITE;
            record->failed_at = t + h;
            break;
        }
        if (sectioning) kept(stepped, &own, run, buf, i, t, s, new, h, EPLAB_STEP_TOLERANCE);
        copy_state(s, new);
        record->accepted = n + 1;
        if (run->watch != EPLAB_UNWATCHED) {
            copy_state(y, s);
            output(y, h, run->post, run->n_post, run->c);
            watched(run, buf, i, (n + 1) * h, y);
        }
    }
    copy_state(buf->X + i * D, s);
    record->samples = k;
}

void eplab_run_fixed(int64_t lo, int64_t hi, int64_t n1, const eplab_run *run, eplab_buffers *buf) {
    eplab_row *scratch = scratch_table(run);
    for (int64_t i = lo; i < hi; i++)
        if (buf->orbit[i].status == EPLAB_RUNNING) fixed_orbit(i, n1, run, buf, scratch);
    free(scratch);
}

#endif /* EPLAB_USE_ORBITS */

/* ------------------------------------------------------------------ the section map */

#ifdef EPLAB_USE_RETURNS

/* Fixed steps of orbit i until its n_returns-th upward crossing (record.returns counts them),
 * every stride-th of them kept; or until `patience` steps pass without one, or it leaves
 * finite values. A later call continues the same trajectory. */
static inline void returns_orbit(int64_t i, int64_t n_returns, int64_t stride, int64_t patience, const eplab_run *run,
                                 eplab_buffers *buf, eplab_row *scratch) {
    eplab_orbit *record = &buf->orbit[i];
    const stepping own = {run, scratch};
    double s[D], new[D], y[D], g0[2], g1[2];
    copy_state(s, buf->X + i * D);
    surface(s, run->c, g0);
    int64_t quiet = 0, n = record->accepted;
    const double h = run->h;
    while (record->returns < n_returns && quiet < patience) {
        copy_state(new, s);
        step(new, h, run->table, run->n_table, run->c);
        if (!finite_state(new)) {
            record->status = EPLAB_NONFINITE;
            break;
        }
        surface(new, run->c, g1);
        int made = 0;
        if (crosses_up(g0, g1)) {
            double tau = crossing(stepped, &own, s, new, h, run->c, EPLAB_STEP_TOLERANCE, y);
            if (tau >= 0.0) {
                made = 1;
                record->returns += 1;
                if (record->returns % stride == 0) keep(buf, i, n * h + tau, y);
            }
        }
        quiet = made ? 0 : quiet + 1;
        copy_state(s, new);
        g0[0] = g1[0];
        g0[1] = g1[1];
        n += 1;
    }
    record->accepted = n;
    copy_state(buf->X + i * D, s);
}

void eplab_run_returns(int64_t lo, int64_t hi, int64_t n_returns, int64_t stride, int64_t patience,
                       const eplab_run *run, eplab_buffers *buf) {
    eplab_row *scratch = scratch_table(run);
    for (int64_t i = lo; i < hi; i++)
        if (buf->orbit[i].status == EPLAB_RUNNING) returns_orbit(i, n_returns, stride, patience, run, buf, scratch);
    free(scratch);
}

#endif /* EPLAB_USE_RETURNS */

/* ------------------------------------------------------------------ tangents at fixed steps */

#ifdef EPLAB_USE_TANGENTS

void eplab_run_tangents(int64_t lo, int64_t hi, int64_t n1, const eplab_run *run, eplab_buffers *buf,
                        eplab_tangents *tangents) {
    const double h = run->h;
    for (int64_t i = lo; i < hi; i++) {
        eplab_orbit *record = &buf->orbit[i];
        eplab_growth g = tangents->growth[i];
        double s[D], v[D];
        copy_state(s, buf->X + i * D);
        copy_state(v, tangents->V + i * D);
        for (int64_t n = record->accepted; n < n1; n++) {
            tangent_step(s, v, h, run->table, run->n_table, run->c);
            tangent_accepted(s, v, s, v, &g, (n + 1) * h, h);
        }
        if (n1 > record->accepted) record->accepted = n1;
        tangent_stored(buf, tangents, i, s, v, &g);
    }
}

#endif /* EPLAB_USE_TANGENTS */

#endif /* EPLAB_HAS_STEP */

#ifdef EPLAB_HAS_BLOCK

#ifdef EPLAB_USE_ENSEMBLES

/* Orbits lo..hi-1 at fixed steps to n1 together, as the columns of a block (coordinates,
 * orbits): each flow one SIMD loop over them; then each orbit's checks, crossings and watch.
 * No samples (fixed_orbit takes those). The running orbits of a block share their step count;
 * the states before the step are a copy of the block, and the section's g, dg/dt at the step's
 * start are kept per orbit. */
void eplab_run_blocks(int64_t lo, int64_t hi, int64_t n1, const eplab_run *run, eplab_buffers *buf) {
    const int64_t m = hi - lo;
    if (m <= 0) return;
    double *W = malloc(sizeof(double) * D * m), *before = malloc(sizeof(double) * D * m);
    double *g0 = malloc(sizeof(double) * 2 * m);
    char *running = malloc(m);
    eplab_row *scratch = scratch_table(run);
    const stepping own = {run, scratch};
    int64_t alive = 0;
    for (int64_t i = 0; i < m; i++) {
        store_column(W, m, i, buf->X + (lo + i) * D);
        running[i] = buf->orbit[lo + i].status == EPLAB_RUNNING;
        alive += running[i];
        surface(buf->X + (lo + i) * D, run->c, g0 + 2 * i);
    }
    const double h = run->h;
    const int sectioning = buf->capacity > 0;
    int64_t steps = buf->orbit[lo].accepted;
    for (int64_t n = steps; n < n1 && alive > 0; n++) {
        memcpy(before, W, sizeof(double) * D * m);
        step_block(W, m, h, run->table, run->n_table, run->c);
        for (int64_t i = 0; i < m; i++) {
            if (!running[i]) continue;
            const int64_t o = lo + i;
            double s[D], new[D];
            load_column(new, W, m, i);
            if (!finite_state(new)) {
                running[i] = 0;
                alive -= 1;
                eplab_orbit *record = &buf->orbit[o];
                record->status = EPLAB_NONFINITE;
                record->failed_at = (n + 1) * h;
                record->accepted = n;
                load_column(buf->X + o * D, before, m, i);
                continue;
            }
            if (sectioning) {
                double g1[2];
                surface(new, run->c, g1);
                if (crosses_up(g0 + 2 * i, g1)) {
                    load_column(s, before, m, i);
                    located(stepped, &own, run, buf, o, n * h, s, new, h, EPLAB_STEP_TOLERANCE);
                }
                g0[2 * i] = g1[0];
                g0[2 * i + 1] = g1[1];
            }
            if (run->watch != EPLAB_UNWATCHED) {
                output(new, h, run->post, run->n_post, run->c);
                watched(run, buf, o, (n + 1) * h, new);
            }
        }
        steps = n + 1;
    }
    for (int64_t i = 0; i < m; i++) {
        if (running[i]) {
            buf->orbit[lo + i].accepted = steps;
            load_column(buf->X + (lo + i) * D, W, m, i);
        }
    }
    free(W), free(before), free(g0), free(running), free(scratch);
}

#endif /* EPLAB_USE_ENSEMBLES */

#ifdef EPLAB_USE_RETURNS

/* returns_orbit for orbits lo..hi-1 together, as the columns of a block: an orbit that has
 * made its returns, stopped returning or left finite values is written back and drops out; its
 * column goes on being stepped, unread, until the block is done. */
void eplab_run_block_returns(int64_t lo, int64_t hi, int64_t n_returns, int64_t stride, int64_t patience,
                             const eplab_run *run, eplab_buffers *buf) {
    const int64_t m = hi - lo;
    if (m <= 0) return;
    double *W = malloc(sizeof(double) * D * m), *before = malloc(sizeof(double) * D * m);
    double *g0 = malloc(sizeof(double) * 2 * m);
    int64_t *quiet = calloc(m, sizeof(int64_t)), *start = malloc(sizeof(int64_t) * m);
    char *running = malloc(m);
    eplab_row *scratch = scratch_table(run);
    const stepping own = {run, scratch};
    int64_t alive = 0;
    for (int64_t i = 0; i < m; i++) {
        const eplab_orbit *record = &buf->orbit[lo + i];
        store_column(W, m, i, buf->X + (lo + i) * D);
        running[i] = record->status == EPLAB_RUNNING && record->returns < n_returns;
        alive += running[i];
        start[i] = record->accepted;
        surface(buf->X + (lo + i) * D, run->c, g0 + 2 * i);
    }
    const double h = run->h;
    for (int64_t n = 0; alive > 0; n++) { /* n: the block's steps so far */
        memcpy(before, W, sizeof(double) * D * m);
        step_block(W, m, h, run->table, run->n_table, run->c);
        for (int64_t i = 0; i < m; i++) {
            if (!running[i]) continue;
            const int64_t o = lo + i;
            eplab_orbit *record = &buf->orbit[o];
            double s[D], new[D], y[D], g1[2];
            load_column(new, W, m, i);
            if (!finite_state(new)) {
                record->status = EPLAB_NONFINITE;
                record->accepted = start[i] + n;
                running[i] = 0;
                alive -= 1;
                load_column(buf->X + o * D, before, m, i);
                continue;
            }
            surface(new, run->c, g1);
            int made = 0;
            if (crosses_up(g0 + 2 * i, g1)) {
                load_column(s, before, m, i);
                double tau = crossing(stepped, &own, s, new, h, run->c, EPLAB_STEP_TOLERANCE, y);
                if (tau >= 0.0) {
                    made = 1;
                    record->returns += 1;
                    if (record->returns % stride == 0) keep(buf, o, (start[i] + n) * h + tau, y);
                }
            }
            g0[2 * i] = g1[0];
            g0[2 * i + 1] = g1[1];
            quiet[i] = made ? 0 : quiet[i] + 1;
            if (record->returns >= n_returns || quiet[i] >= patience) {
                record->accepted = start[i] + n + 1;
                running[i] = 0;
                alive -= 1;
                copy_state(buf->X + o * D, new);
            }
        }
    }
    free(W), free(before), free(g0), free(quiet), free(start), free(running), free(scratch);
}

#endif /* EPLAB_USE_RETURNS */

#ifdef EPLAB_USE_TANGENTS

/* tangents for orbits lo..hi-1 together, as the columns of a block: each flow and its
 * Jacobian one SIMD loop over them, then each vector renormalised and its growth folded in. */
void eplab_run_tangent_blocks(int64_t lo, int64_t hi, int64_t n1, const eplab_run *run, eplab_buffers *buf,
                              eplab_tangents *tangents) {
    const int64_t m = hi - lo;
    if (m <= 0) return;
    double *W = malloc(sizeof(double) * D * m), *U = malloc(sizeof(double) * D * m);
    double *n2 = malloc(sizeof(double) * m), *r = malloc(sizeof(double) * m);
    eplab_growth *g = malloc(sizeof(eplab_growth) * m);
    for (int64_t i = 0; i < m; i++) {
        store_column(W, m, i, buf->X + (lo + i) * D);
        store_column(U, m, i, tangents->V + (lo + i) * D);
        g[i] = tangents->growth[lo + i];
    }
    const double h = run->h;
    for (int64_t n = buf->orbit[lo].accepted; n < n1; n++) {
        tangent_step_block(W, U, m, h, run->table, run->n_table, run->c);
        /* |v|^2, 1 / |v| and the renormalised vectors, each a loop over the orbits (SIMD lanes) */
        for (int64_t i = 0; i < m; i++) n2[i] = 0.0;
        for (int q = 0; q < D; q++)
            for (int64_t i = 0; i < m; i++) n2[i] += U[q * m + i] * U[q * m + i];
        for (int64_t i = 0; i < m; i++) r[i] = 1.0 / sqrt(n2[i]);
        for (int q = 0; q < D; q++)
            for (int64_t i = 0; i < m; i++) U[q * m + i] *= r[i];
        for (int64_t i = 0; i < m; i++) folded(&g[i], n2[i], (n + 1) * h, h);
    }
    for (int64_t i = 0; i < m; i++) {
        eplab_orbit *record = &buf->orbit[lo + i];
        if (n1 > record->accepted) record->accepted = n1;
        load_column(buf->X + (lo + i) * D, W, m, i);
        load_column(tangents->V + (lo + i) * D, U, m, i);
        tangents->growth[lo + i] = g[i];
    }
    free(W), free(U), free(n2), free(r), free(g);
}

#endif /* EPLAB_USE_TANGENTS */

#endif /* EPLAB_HAS_BLOCK */

#ifdef EPLAB_HAS_PAIR

#ifdef EPLAB_USE_ORBITS

/* Orbit i with an embedded pair's steps under error control until t_stop, landing on the
 * sample times and on t_end; time a compensated sum of the accepted steps. */
static inline void adaptive_orbit(int64_t i, double t_stop, double t_end, const eplab_run *run, eplab_buffers *buf,
                                  eplab_row *scratch) {
    eplab_orbit *record = &buf->orbit[i];
    const eplab_control *control = &run->control;
    const stepping own = {run, scratch};
    double s[D], new[D], err[D];
    copy_state(s, buf->X + i * D);
    double t = record->t, comp = record->compensation, h = record->h;
    while (t < t_stop) {
        int landing;
        double target = landing_target(buf, i, t_end);
        double h_try = trial(control, h, t, target, &landing);
        pair(s, h_try, run->c, new, err);
        if (!controlled(control, s, new, err, &h, h_try, landing, t, record)) {
            if (record->status != EPLAB_RUNNING) break;
            continue;
        }
        if (buf->capacity > 0) kept(stepped, &own, run, buf, i, t, s, new, h_try, EPLAB_STEP_TOLERANCE);
        accepted(&t, &comp, h_try, target, landing, record);
        copy_state(s, new);
        if (landing) landed(buf, i, t, s);
        if (run->watch != EPLAB_UNWATCHED) watched(run, buf, i, t, s);
        if (t >= t_end) break;
    }
    copy_state(buf->X + i * D, s);
    record->t = t, record->compensation = comp, record->h = h;
}

void eplab_run_adaptive(int64_t lo, int64_t hi, double t_stop, double t_end, const eplab_run *run, eplab_buffers *buf) {
    eplab_row *scratch = scratch_table(run);
    for (int64_t i = lo; i < hi; i++)
        if (buf->orbit[i].status == EPLAB_RUNNING) adaptive_orbit(i, t_stop, t_end, run, buf, scratch);
    free(scratch);
}

#endif /* EPLAB_USE_ORBITS */

#ifdef EPLAB_USE_TANGENTS

/* Orbits and their tangent vectors under the pair's error control on the state alone; the
 * tangent vector takes the same steps. */
void eplab_run_adaptive_tangents(int64_t lo, int64_t hi, double t_stop, double t_end, const eplab_run *run,
                                 eplab_buffers *buf, eplab_tangents *tangents) {
    const eplab_control *control = &run->control;
    for (int64_t i = lo; i < hi; i++) {
        eplab_orbit *record = &buf->orbit[i];
        if (record->status != EPLAB_RUNNING) continue;
        eplab_growth g = tangents->growth[i];
        double s[D], v[D], new[D], w[D], err[D];
        copy_state(s, buf->X + i * D);
        copy_state(v, tangents->V + i * D);
        double t = record->t, comp = record->compensation, h = record->h;
        while (t < t_stop) {
            int landing;
            double h_try = trial(control, h, t, t_end, &landing);
            tangent_pair(s, v, h_try, run->c, new, w, err);
            if (!controlled(control, s, new, err, &h, h_try, landing, t, record)) {
                if (record->status != EPLAB_RUNNING) break;
                continue;
            }
            accepted(&t, &comp, h_try, t_end, landing, record);
            tangent_accepted(s, v, new, w, &g, t, h_try);
            if (t >= t_end) break;
        }
        tangent_stored(buf, tangents, i, s, v, &g);
        record->t = t, record->compensation = comp, record->h = h;
    }
}

#endif /* EPLAB_USE_TANGENTS */

#endif /* EPLAB_HAS_PAIR */

#ifdef EPLAB_HAS_TAYLOR
/* Self-stepping: the method's kernel fills the coefficients of its series at s and says the
 * step they allow; the series summed at any tau in it is the dense output, on which crossings
 * are found to round-off with no further step. */

/* the series of rows 0..D-1 of a coefficient array W summed at tau (Horner): coefficient i of
 * row k at W[(k (order + 1) + i) lanes] */
typedef struct {
    const double *W;
    int64_t order, lanes;
} series;

static inline void summed(const void *context, const double *s, double tau, double *out) {
    (void)s;
    const series *z = context;
    for (int q = 0; q < D; q++) {
        const double *w = z->W + q * (z->order + 1) * z->lanes;
        double y = w[z->order * z->lanes];
        for (int64_t i = z->order - 1; i >= 0; i--) y = y * tau + w[i * z->lanes];
        out[q] = y;
    }
}

#ifdef EPLAB_USE_ORBITS

/* Orbits lo..hi-1, each with its own steps until t_stop, landing on the sample times and t_end. */
void eplab_run_taylor(int64_t lo, int64_t hi, double t_stop, double t_end, const eplab_run *run, eplab_buffers *buf) {
    double *W = malloc(sizeof(double) * TAYLOR_ROWS * (EPLAB_TAYLOR_ORDER + 1));
    const series z = {W, EPLAB_TAYLOR_ORDER, 1};
    for (int64_t i = lo; i < hi; i++) {
        eplab_orbit *record = &buf->orbit[i];
        if (record->status != EPLAB_RUNNING) continue;
        double s[D], new[D];
        copy_state(s, buf->X + i * D);
        double t = record->t, comp = record->compensation;
        while (t < t_stop) {
            int landing;
            double target = landing_target(buf, i, t_end);
            double h_try = trial(&run->control, taylor(s, W, run->c), t, target, &landing);
            summed(&z, s, h_try, new);
            if (!finite_state(new)) {
                record->status = EPLAB_NONFINITE;
                record->failed_at = t;
                break;
            }
            if (buf->capacity > 0) kept(summed, &z, run, buf, i, t, s, new, h_try, 0.0); /* to round-off */
            accepted(&t, &comp, h_try, target, landing, record);
            copy_state(s, new);
            if (landing) landed(buf, i, t, s);
            if (run->watch != EPLAB_UNWATCHED) watched(run, buf, i, t, s);
            if (t >= t_end) break;
        }
        copy_state(buf->X + i * D, s);
        record->t = t, record->compensation = comp;
    }
    free(W);
}

#endif /* EPLAB_USE_ORBITS */

#ifdef EPLAB_USE_ENSEMBLES

/* Orbits lo..hi-1 by Taylor's method EPLAB_LANES at a time, as the lanes of one block
 * (heyoka's batch mode): every recurrence one SIMD loop over them, each lane its own step from
 * its own coefficients. Then each orbit's checks, crossings (on its series) and watch. A lane
 * that has reached t_stop idles at a step of 0, and so do the lanes a block of fewer orbits
 * leaves empty (holding its first orbit's state). No samples (eplab_run_taylor takes those). */
void eplab_run_taylor_blocks(int64_t lo, int64_t hi, double t_stop, double t_end, const eplab_run *run,
                             eplab_buffers *buf) {
    const int64_t L = EPLAB_LANES;
    double *W = malloc(sizeof(double) * TAYLOR_ROWS * (EPLAB_TAYLOR_ORDER + 1) * L);
    const int sectioning = buf->capacity > 0;
    for (int64_t b = lo; b < hi; b += L) {
        const int64_t m = hi - b < L ? hi - b : L;
        double S[D * EPLAB_LANES], before[D * EPLAB_LANES], h[EPLAB_LANES], t[EPLAB_LANES], comp[EPLAB_LANES];
        int active[EPLAB_LANES], landing[EPLAB_LANES];
        for (int64_t l = 0; l < L; l++) store_column(S, L, l, buf->X + (b + (l < m ? l : m - 1)) * D);
        for (int64_t l = 0; l < m; l++) t[l] = buf->orbit[b + l].t, comp[l] = buf->orbit[b + l].compensation;
        memcpy(before, S, sizeof S);
        for (;;) {
            int alive = 0;
            for (int64_t l = 0; l < m; l++) {
                active[l] = buf->orbit[b + l].status == EPLAB_RUNNING && t[l] < t_stop;
                alive += active[l];
            }
            if (!alive) break;
            taylor_block(S, W, run->c, h);
            for (int64_t l = 0; l < L; l++) {
                landing[l] = 0;
                if (l < m && active[l])
                    h[l] = trial(&run->control, h[l], t[l], t_end, &landing[l]);
                else
                    h[l] = 0.0;
            }
            /* each lane's series summed at its own step, the lanes innermost */
            for (int q = 0; q < D; q++) {
                const double *w = W + q * (EPLAB_TAYLOR_ORDER + 1) * L;
                for (int64_t l = 0; l < L; l++) S[q * L + l] = w[EPLAB_TAYLOR_ORDER * L + l];
                for (int64_t i = EPLAB_TAYLOR_ORDER - 1; i >= 0; i--)
                    for (int64_t l = 0; l < L; l++) S[q * L + l] = S[q * L + l] * h[l] + w[i * L + l];
            }
            for (int64_t l = 0; l < m; l++) {
                if (!active[l]) continue;
                const int64_t o = b + l;
                eplab_orbit *record = &buf->orbit[o];
                double s[D], new[D];
                load_column(s, before, L, l);
                load_column(new, S, L, l);
                if (!finite_state(new)) { /* the orbit keeps its last finite state; its lane idles */
                    record->status = EPLAB_NONFINITE;
                    record->failed_at = t[l];
                    copy_state(buf->X + o * D, s);
                    continue;
                }
                if (sectioning) {
                    const series z = {W + l, EPLAB_TAYLOR_ORDER, L};
                    kept(summed, &z, run, buf, o, t[l], s, new, h[l], 0.0);
                }
                accepted(&t[l], &comp[l], h[l], t_end, landing[l], record);
                if (run->watch != EPLAB_UNWATCHED) watched(run, buf, o, t[l], new);
                store_column(before, L, l, new);
            }
        }
        for (int64_t l = 0; l < m; l++) {
            eplab_orbit *record = &buf->orbit[b + l];
            if (record->status == EPLAB_RUNNING) load_column(buf->X + (b + l) * D, S, L, l);
            record->t = t[l], record->compensation = comp[l];
        }
    }
    free(W);
}



#endif /* EPLAB_USE_ENSEMBLES */

#ifdef EPLAB_USE_TANGENTS

/* Orbits and their tangent vectors on the series of the variational equations; the step from
 * the state's coefficients alone. */
void eplab_run_taylor_tangents(int64_t lo, int64_t hi, double t_stop, double t_end, const eplab_run *run,
                               eplab_buffers *buf, eplab_tangents *tangents) {
    const int64_t order = run->order;
    double *W = malloc(sizeof(double) * TANGENT_TAYLOR_ROWS * (order + 1));
    const series state = {W, order, 1}, vector = {W + D * (order + 1), order, 1};
    for (int64_t i = lo; i < hi; i++) {
        eplab_orbit *record = &buf->orbit[i];
        if (record->status != EPLAB_RUNNING) continue;
        eplab_growth g = tangents->growth[i];
        double s[D], v[D], new[D], w[D];
        copy_state(s, buf->X + i * D);
        copy_state(v, tangents->V + i * D);
        double t = record->t, comp = record->compensation;
        while (t < t_stop) {
            int landing;
            double h_try = trial(&run->control, tangent_taylor(s, v, order, W, run->c), t, t_end, &landing);
            summed(&state, s, h_try, new);
            summed(&vector, v, h_try, w);
            if (!finite_state(new)) {
                record->status = EPLAB_NONFINITE;
                record->failed_at = t;
                break;
            }
            accepted(&t, &comp, h_try, t_end, landing, record);
            tangent_accepted(s, v, new, w, &g, t, h_try);
            if (t >= t_end) break;
        }
        tangent_stored(buf, tangents, i, s, v, &g);
        record->t = t, record->compensation = comp;
    }
    free(W);
}

#endif /* EPLAB_USE_TANGENTS */

#endif /* EPLAB_HAS_TAYLOR */

#undef D
