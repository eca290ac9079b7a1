/* The downwash particle system's hot paths, compiled with the system C compiler and called
   through ctypes by bullet_swarm/physics/downwash/native.py, which builds this file (flags,
   on-disk cache) and documents each kernel's numpy twin, the reference and the fallback.

   Same numbers as numpy, to rounding: the same operations in the same order, built without
   contraction into fused multiply-adds (-ffp-contract=off), calling libm (where numpy runs
   its own vectorised log1p, sin and cos, e.g. with AVX-512, they differ in the last bit).

   The particle field layout is not written here. The row of each field in the state array
   (OX ... BIRTH_STEP, N_FIELDS) and the fates (EXPIRES, GROUNDS, ABSORBED) are defined once,
   in bullet_swarm/physics/downwash/particles.py; the scratch rows of the work array (S0, S1,
   U1, H2, W2, G2, WAKE, after the gathered fields 0..DEATH_T) in native.py. native.py passes
   all of them as -D flags at build time (-DOX=0 -DOY=1 ...). */

#ifndef N_FIELDS
#error "the particle field layout comes as -D flags: build this file through native.py"
#endif

#include <math.h>
#include <pthread.h>
#include <signal.h>
#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

/* The drone-pair loop is built for the widest vectors the CPU has (AVX-512, AVX2, else SSE2),
   chosen when the library loads (GCC's function multi-versioning): the same operations lane by
   lane, so the same numbers whichever runs. */
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ >= 12 && defined(__x86_64__) \
    && defined(__linux__)
#define WIDEST __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#else
#define WIDEST
#endif

/* Threads. A kernel's work is cut into a fixed number of chunks, chosen by the caller from
   the size of the work alone; the threads claim the chunks in turn from a shared counter, and
   each chunk writes only its own outputs, which the kernel puts together in chunk order. So
   the numbers are the same whichever thread runs a chunk and however many threads there are
   (one: the calling thread runs every chunk), and a thread that the machine slows down (a
   core busy with another process) takes fewer chunks instead of holding the others up. */
#define MAX_CHUNKS 64      /* the chunks a call can hold (native.MAX_CHUNKS: how many it cuts) */
/* MAX_THREADS, the threads a call may use at most: native.MAX_THREADS, as a -D flag */

typedef void (*ChunkFn)(void *job, int64_t chunk, int64_t thread);

typedef struct {
    atomic_llong next;
    int64_t chunks;
    ChunkFn run;
    void *job;
} Team;

typedef struct {
    Team *team;
    int64_t thread;
} Worker;

static void team_work(Team *t, int64_t thread)
{
    for (;;) {
        int64_t c = (int64_t)atomic_fetch_add(&t->next, 1);
        if (c >= t->chunks) return;
        t->run(t->job, c, thread);
    }
}

static void *team_thread(void *arg)
{
    Worker *w = arg;
    team_work(w->team, w->thread);
    return NULL;
}

/* run(job, c, thread) for every chunk c in [0, chunks) on up to `threads` threads, this one
   included (thread 0); a thread that cannot be started leaves its chunks to the others. The
   helpers start with every signal blocked: a Ctrl-C or SIGTERM reaches the calling thread,
   whose handler (Python's) sees it when the call returns. */
static void team_run(ChunkFn run, void *job, int64_t chunks, int64_t threads)
{
    Team t;
    atomic_init(&t.next, 0);
    t.chunks = chunks;
    t.run = run;
    t.job = job;
    threads = threads < chunks ? threads : chunks;
    threads = threads < MAX_THREADS ? threads : MAX_THREADS;
    pthread_t ids[MAX_THREADS];
    Worker workers[MAX_THREADS];
    int started[MAX_THREADS] = {0};
    if (threads > 1) {
        sigset_t all, before;
        sigfillset(&all);
        pthread_sigmask(SIG_SETMASK, &all, &before);
        for (int64_t h = 1; h < threads; h++) {
            workers[h] = (Worker){&t, h};
            started[h] = pthread_create(&ids[h], NULL, team_thread, &workers[h]) == 0;
        }
        pthread_sigmask(SIG_SETMASK, &before, NULL);
    }
    team_work(&t, 0);
    for (int64_t h = 1; h < threads; h++)
        if (started[h]) pthread_join(ids[h], NULL);
}

/* the first item of chunk c of `chunks` over `count` items */
static int64_t chunk_start(int64_t count, int64_t c, int64_t chunks)
{
    return (int64_t)((__int128)count * c / chunks);
}

static const int GATHERED[] = {OX, OY, OZ, DX, DY, DZ, U0, CORE, EMITTER, BIRTH_T, DEATH_T};

/* particles.distance_at, same operations in the same order */
static double distance_at(double age, double u0, double core, double q, double core2,
                          double core_t)
{
    age = age > 0.0 ? age : 0.0;
    double beyond = q * age - core2;
    return u0 * (age < core_t ? age : core_t) + sqrt(beyond > core2 ? beyond : core2) - core;
}

/* rotations.quat_to_rotmat for one unit quaternion (x, y, z, w): R (body -> world), row-major;
   the polynomial of rotations.rotmat_sx (numpy sums the quaternion's outer products instead:
   the same matrix to rounding) */
static void rotmat(const double *restrict q, double *restrict r)
{
    double x = q[0], y = q[1], z = q[2], w = q[3];
    r[0] = w * w + x * x - y * y - z * z;
    r[1] = 2.0 * (x * y - w * z);
    r[2] = 2.0 * (x * z + w * y);
    r[3] = 2.0 * (x * y + w * z);
    r[4] = w * w - x * x + y * y - z * z;
    r[5] = 2.0 * (y * z - w * x);
    r[6] = 2.0 * (x * z - w * y);
    r[7] = 2.0 * (y * z + w * x);
    r[8] = w * w - x * x - y * y + z * z;
}

/* the pairs of the k particles given with m drones (cand[0, m), or 0 .. m - 1 when cand is
   NULL; centres of stride centre_stride): running minima over the drones of h² (to the path
   left, s in [s1, s1 + len]), |c - x1|², the squared distance from the window's segment
   (s in [s0, s1]) and, over the drones with h² <= limit2 (its L²), how far the particle is
   ahead of the drone along its line (s1 - along); its emitter is never a target */
WIDEST static void pairs(int64_t k, const double *restrict centres, int64_t centre_stride,
                         const int64_t *restrict cand, int64_t m,
                         const double *restrict ox, const double *restrict oy,
                         const double *restrict oz, const double *restrict dx,
                         const double *restrict dy, const double *restrict dz,
                         const double *restrict emitter, const double *restrict s0,
                         const double *restrict s1, const double *restrict len,
                         const double *restrict limit2, double *restrict h2,
                         double *restrict w2, double *restrict g2, double *restrict k1)
{
    for (int64_t e = 0; e < m; e++) {
        int64_t jj = cand != NULL ? cand[e] : e;
        const double *c = centres + jj * centre_stride;
        double cx = c[0], cy = c[1], cz = c[2], j = (double)jj;
        for (int64_t a = 0; a < k; a++) {
            double wx = cx - ox[a], wy = cy - oy[a], wz = cz - oz[a];
            double along = wx * dx[a] + wy * dy[a] + wz * dz[a];
            double perp2 = wx * wx + wy * wy + wz * wz - along * along;
            perp2 = emitter[a] == j ? INFINITY : perp2;
            double ahead = along - s1[a];
            double to_point = perp2 + ahead * ahead;
            double up = ahead > 0.0 ? ahead : 0.0;
            double past = ahead - (up < len[a] ? up : len[a]);
            double beside = perp2 + past * past;
            double lo = along > s0[a] ? along : s0[a];
            double off = along - (lo < s1[a] ? lo : s1[a]);
            double seg = perp2 + off * off;
            double gap = beside <= limit2[a] ? s1[a] - along : INFINITY;   /* behind by */
            w2[a] = to_point < w2[a] ? to_point : w2[a];
            h2[a] = beside < h2[a] ? beside : h2[a];
            g2[a] = seg < g2[a] ? seg : g2[a];
            k1[a] = gap < k1[a] ? gap : k1[a];
        }
    }
}

/* The drones' grid: each drone is put in the bucket of the horizontal cell (side `cell`) of
   its centre, buckets = mask + 1 (a power of two) by a hash of the cell; start[b] .. start[b
   + 1] index its drones in order[]. Different cells may share a bucket: a query then gets
   more drones than it asked for, which the minima never mind. */
typedef struct {
    const double *centres;
    int64_t centre_stride, n;
    double inv_cell;
    uint64_t mask;
    int64_t *start, *order, *stamp, *cand;
    int64_t tag;
} Grid;

static int64_t cell_index(double x, double inv_cell)
{
    double q = floor(x * inv_cell);
    return q > -1e15 && q < 1e15 ? (int64_t)q : 0;     /* (and NaN: 0) */
}

static uint64_t bucket(int64_t ix, int64_t iy, uint64_t mask)
{
    uint64_t h = (uint64_t)ix * 0x9E3779B97F4A7C15ull ^ (uint64_t)iy * 0xC2B2AE3D27D4EB4Full;
    return (h ^ (h >> 29)) & mask;
}

static void grid_build(Grid *g)
{
    int64_t buckets = (int64_t)g->mask + 1;
    for (int64_t b = 0; b <= buckets; b++) g->start[b] = 0;
    for (int64_t j = 0; j < g->n; j++) {
        const double *c = g->centres + j * g->centre_stride;
        g->start[bucket(cell_index(c[0], g->inv_cell), cell_index(c[1], g->inv_cell),
                        g->mask) + 1] += 1;
    }
    for (int64_t b = 0; b < buckets; b++) g->start[b + 1] += g->start[b];
    for (int64_t j = g->n - 1; j >= 0; j--) {   /* ends become starts, drones ascending */
        const double *c = g->centres + j * g->centre_stride;
        uint64_t b = bucket(cell_index(c[0], g->inv_cell), cell_index(c[1], g->inv_cell),
                            g->mask);
        g->order[--g->start[b + 1]] = j;
    }
    /* start[b + 1] now holds the start of bucket b: shift */
    for (int64_t b = 0; b < buckets; b++) g->start[b] = g->start[b + 1];
    g->start[buckets] = g->n;
    for (int64_t j = 0; j < g->n; j++) g->stamp[j] = -1;
    g->tag = 0;
}

/* the drones whose centre lies in the box [lo, hi] (and maybe a few others), into g->cand */
static int64_t grid_query(Grid *g, const double *lo, const double *hi)
{
    int64_t x0 = cell_index(lo[0], g->inv_cell), x1 = cell_index(hi[0], g->inv_cell);
    int64_t y0 = cell_index(lo[1], g->inv_cell), y1 = cell_index(hi[1], g->inv_cell);
    int64_t m = 0, tag = g->tag++;
    double cells = ((double)(x1 - x0) + 1.0) * ((double)(y1 - y0) + 1.0);
    if (!(cells <= (double)(g->mask + 1))) {    /* a box wider than the grid: every drone */
        for (int64_t j = 0; j < g->n; j++) {
            const double *c = g->centres + j * g->centre_stride;
            if (c[0] >= lo[0] && c[0] <= hi[0] && c[1] >= lo[1] && c[1] <= hi[1]
                && c[2] >= lo[2] && c[2] <= hi[2])
                g->cand[m++] = j;
        }
        return m;
    }
    for (int64_t ix = x0; ix <= x1; ix++)
        for (int64_t iy = y0; iy <= y1; iy++) {
            uint64_t b = bucket(ix, iy, g->mask);
            for (int64_t e = g->start[b]; e < g->start[b + 1]; e++) {
                int64_t j = g->order[e];
                const double *c = g->centres + j * g->centre_stride;
                if (g->stamp[j] == tag || c[0] < lo[0] || c[0] > hi[0] || c[1] < lo[1]
                    || c[1] > hi[1] || c[2] < lo[2] || c[2] > hi[2])
                    continue;
                g->stamp[j] = tag;
                g->cand[m++] = j;
            }
        }
    return m;
}

static void grid_pairs(int64_t k, int64_t row, Grid *grid, double **w,
                       int64_t *restrict perm, const int64_t *restrict key,
                       int64_t *restrict count, uint64_t group_mask);
static int64_t finish_block(double *restrict data, int64_t stride, const int64_t *restrict due,
                            int64_t k, double **w, double t0, double t1, double v,
                            double margin, double radius, double lookahead,
                            int64_t *restrict out_i, double *restrict out_f,
                            int64_t out_stride, int64_t m);

/* Per particle of a block: the distance travelled at the window's start and end (S0, S1),
   what is left of its path (LEN), its look-ahead L² (LA2), its speed at the window's end (U1)
   and how far its query box is widened (WIDEN). Lane by lane, no row aliases another. */
WIDEST static void figures(int64_t k, double t0, double t1, double v, double margin,
                           double radius, double lookahead, const double *restrict u0r,
                           const double *restrict corer, const double *restrict birthr,
                           const double *restrict deathr, double *restrict s0r,
                           double *restrict s1r, double *restrict lenr, double *restrict la2r,
                           double *restrict u1r, double *restrict widenr)
{
    for (int64_t a = 0; a < k; a++) {
        /* Q, CORE2, CORE_T as emission computes them (the same floats; fewer rows to read) */
        double u0 = u0r[a], core = corer[a], q = 2.0 * u0 * core, c2 = core * core;
        double ct = core / u0, birth = birthr[a];
        double s = distance_at(t1 - birth, u0, core, q, c2, ct);
        double s0 = distance_at(t0 - birth, u0, core, q, c2, ct);
        double left = distance_at(deathr[a] - birth, u0, core, q, c2, ct) - s;
        left = left > 0.0 ? left : 0.0;
        s1r[a] = s;
        s0r[a] = s0;
        lenr[a] = left;
        /* its look-ahead L: LOOKAHEAD_M, or less if no drone farther can reach it in its life */
        double la = margin + v * (deathr[a] - t1);
        la = la < lookahead ? la : lookahead;
        la = la > 0.0 ? la : 0.0;
        la2r[a] = la * la;
        /* the query box is widened by max(L, r) (+ 1 nm against rounding) */
        widenr[a] = (la > radius ? la : radius) + 1e-9;
        double ratio = core / (s > 1e-12 ? s : 1e-12);           /* particles.speed_at */
        u1r[a] = u0 * (ratio < 1.0 ? ratio : 1.0);
    }
}

/* Per particle of a block: its query box [lo, hi], its segment from x0 (the window's start)
   to where it dies widened by WIDEN (every drone that can count for it), and its group key,
   the hashed horizontal cell of its position at the window's end. */
WIDEST static void boxes(int64_t k, const double *restrict ox, const double *restrict oy,
                         const double *restrict oz, const double *restrict dx,
                         const double *restrict dy, const double *restrict dz,
                         const double *restrict s0r, const double *restrict s1r,
                         const double *restrict lenr, const double *restrict widenr,
                         double *restrict lox, double *restrict loy, double *restrict loz,
                         double *restrict hix, double *restrict hiy, double *restrict hiz,
                         int64_t *restrict key, double inv_cell, uint64_t group_mask)
{
    for (int64_t a = 0; a < k; a++) {
        double s0 = s0r[a], s = s1r[a], far = s + lenr[a], widen = widenr[a];
        double p0 = ox[a] + s0 * dx[a], p1 = ox[a] + far * dx[a];
        lox[a] = (p0 < p1 ? p0 : p1) - widen;
        hix[a] = (p0 < p1 ? p1 : p0) + widen;
        p0 = oy[a] + s0 * dy[a], p1 = oy[a] + far * dy[a];
        loy[a] = (p0 < p1 ? p0 : p1) - widen;
        hiy[a] = (p0 < p1 ? p1 : p0) + widen;
        p0 = oz[a] + s0 * dz[a], p1 = oz[a] + far * dz[a];
        loz[a] = (p0 < p1 ? p0 : p1) - widen;
        hiz[a] = (p0 < p1 ? p1 : p0) + widen;
        key[a] = (int64_t)bucket(cell_index(ox[a] + s * dx[a], inv_cell),
                                 cell_index(oy[a] + s * dy[a], inv_cell), group_mask);
    }
}

/* Up to this many drones, every particle due is tested against all of them (as fast as the
   grid there, without its sorting). */
#define ALL_PAIRS_MAX 32

/* One block of k particles due (storage indices due[0, k), ascending), with work rows of
   stride `row` (>= k); appends its rays to out_i / out_f (rows of stride `out_stride`) from m on
   and returns the new count. */
static int64_t cull_block(double *restrict data, int64_t stride, const int64_t *restrict due,
                          int64_t k, Grid *grid, uint64_t group_mask, double t0, double t1,
                          double v,
                          double margin, double radius, double lookahead,
                          double *restrict work, int64_t row, int64_t *restrict perm,
                          int64_t *restrict key, int64_t *restrict count,
                          int64_t *restrict out_i, double *restrict out_f,
                          int64_t out_stride, int64_t m)
{
    for (unsigned f = 0; f < sizeof GATHERED / sizeof GATHERED[0]; f++) {
        const double *restrict src = data + GATHERED[f] * stride;
        double *restrict dst = work + GATHERED[f] * row;
        for (int64_t a = 0; a < k; a++) dst[a] = src[due[a]];
    }
    double *w[WORK_ROWS];
    for (int f = 0; f < WORK_ROWS; f++) w[f] = work + f * row;
    int all_pairs = grid->n <= ALL_PAIRS_MAX;
    figures(k, t0, t1, v, margin, radius, lookahead, w[U0], w[CORE], w[BIRTH_T], w[DEATH_T],
            w[S0], w[S1], w[LEN], w[LA2], w[U1], w[WIDEN]);
    if (!all_pairs)
        boxes(k, w[OX], w[OY], w[OZ], w[DX], w[DY], w[DZ], w[S0], w[S1], w[LEN], w[WIDEN],
              w[LO], w[LO_Y], w[LO_Z], w[HI], w[HI_Y], w[HI_Z], key, grid->inv_cell,
              group_mask);
    if (all_pairs) {                /* a few drones: each particle against all of them */
        for (int64_t a = 0; a < k; a++) w[H2][a] = w[W2][a] = w[G2][a] = w[K1][a] = INFINITY;
        pairs(k, grid->centres, grid->centre_stride, NULL, grid->n, w[OX], w[OY], w[OZ], w[DX],
              w[DY], w[DZ], w[EMITTER], w[S0], w[S1], w[LEN], w[LA2], w[H2], w[W2], w[G2],
              w[K1]);
    } else {
        grid_pairs(k, row, grid, w, perm, key, count, group_mask);
    }
    return finish_block(data, stride, due, k, w, t0, t1, v, margin, radius, lookahead, out_i,
                        out_f, out_stride, m);
}

/* A group's particles are laid out in the Z rows padded to a whole number of these (copies of
   its last particle, whose minima are dropped): the pairs' loop then runs on whole vectors
   (AVX-512: 8 doubles), with no scalar remainder. */
#define PAD_LANES 8

/* The pairs of a block through the grid: the particles sorted by bucket, each bucket's
   against the drones in the box of its particles' boxes; the minima back in block order. */
static void grid_pairs(int64_t k, int64_t row, Grid *grid, double **w,
                       int64_t *restrict perm, const int64_t *restrict key,
                       int64_t *restrict count, uint64_t group_mask)
{
    /* counting sort of the block by group (the hashed cell of each particle's position):
       perm[count[b] .. count[b + 1]) */
    int64_t buckets = (int64_t)group_mask + 1;
    for (int64_t b = 0; b <= buckets; b++) count[b] = 0;
    for (int64_t a = 0; a < k; a++) count[key[a] + 1] += 1;
    for (int64_t b = 0; b < buckets; b++) count[b + 1] += count[b];
    for (int64_t a = k - 1; a >= 0; a--) perm[--count[key[a] + 1]] = a;
    for (int64_t b = 0; b < buckets; b++) count[b] = count[b + 1];
    count[buckets] = k;
    static const int SORTED_FROM[] = {OX, OY, OZ, DX, DY, DZ, EMITTER, S0, S1, LEN, LA2};
    static const int SORTED_TO[] = {ZOX, ZOY, ZOZ, ZDX, ZDY, ZDZ, ZEM, ZS0, ZS1, ZLEN, ZLA2};
    for (int64_t b = 0; b < buckets; b++) {
        int64_t q0 = count[b], q1 = count[b + 1], size = q1 - q0;
        if (size == 0) continue;
        double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
        for (int64_t q = q0; q < q1; q++) {
            int64_t a = perm[q];
            for (int c = 0; c < 3; c++) {
                lo[c] = w[LO + c][a] < lo[c] ? w[LO + c][a] : lo[c];
                hi[c] = w[HI + c][a] > hi[c] ? w[HI + c][a] : hi[c];
            }
        }
        int64_t nc = grid_query(grid, lo, hi);
        if (nc == 0) {
            for (int64_t q = q0; q < q1; q++) {
                int64_t a = perm[q];
                w[H2][a] = w[W2][a] = w[G2][a] = w[K1][a] = INFINITY;
            }
            continue;
        }
        /* the group in the Z rows from 0, padded (within the rows' length) */
        int64_t padded = (size + PAD_LANES - 1) / PAD_LANES * PAD_LANES;
        padded = padded <= row ? padded : size;
        for (unsigned f = 0; f < sizeof SORTED_FROM / sizeof SORTED_FROM[0]; f++) {
            const double *restrict src = w[SORTED_FROM[f]];
            double *restrict dst = w[SORTED_TO[f]];
            for (int64_t q = 0; q < size; q++) dst[q] = src[perm[q0 + q]];
            for (int64_t q = size; q < padded; q++) dst[q] = dst[size - 1];
        }
        for (int64_t q = 0; q < padded; q++)
            w[ZH2][q] = w[ZW2][q] = w[ZG2][q] = w[ZK1][q] = INFINITY;
        pairs(padded, grid->centres, grid->centre_stride, grid->cand, nc, w[ZOX], w[ZOY],
              w[ZOZ], w[ZDX], w[ZDY], w[ZDZ], w[ZEM], w[ZS0], w[ZS1], w[ZLEN], w[ZLA2], w[ZH2],
              w[ZW2], w[ZG2], w[ZK1]);
        for (int64_t q = 0; q < size; q++) {
            int64_t a = perm[q0 + q];
            w[H2][a] = w[ZH2][q];
            w[W2][a] = w[ZW2][q];
            w[G2][a] = w[ZG2][q];
            w[K1][a] = w[ZK1][q];
        }
    }
}

/* A block's wake-up times (WAKE) from the minima (see cull_block), lane by lane. */
WIDEST static void wake_times(int64_t k, double t1, double v, double margin, double radius,
                              double window, const double *restrict la2r,
                              const double *restrict h2, const double *restrict w2,
                              const double *restrict speed, const double *restrict s1r,
                              const double *restrict lenr, const double *restrict corer,
                              const double *restrict u0r, const double *restrict k1,
                              const double *restrict death, double *restrict wake)
{
    double inv_v = 1.0 / v;
    for (int64_t a = 0; a < k; a++) {
        double limit2 = la2r[a], far_slow = (sqrt(limit2) - margin) * inv_v;
        double h = h2[a] < limit2 ? h2[a] : limit2, d = w2[a] < limit2 ? w2[a] : limit2;
        double slow = (sqrt(h > 0.0 ? h : 0.0) - margin) * inv_v;
        double fast = (sqrt(d > 0.0 ? d : 0.0) - margin) / (speed[a] + v);
        /* catching up from behind: the particle never slows below its speed where it dies */
        double end = s1r[a] + lenr[a], ratio = corer[a] / (end > 1e-12 ? end : 1e-12);
        double slowest = u0r[a] * (ratio < 1.0 ? ratio : 1.0), gap = k1[a];
        double catch = v > slowest ? (gap - radius - slowest * window) / (v - slowest)
                       : gap > radius + slowest * window ? INFINITY : -INFINITY;
        catch = catch < far_slow ? catch : far_slow;
        double delay = slow > fast ? slow : fast;
        delay = delay > catch ? delay : catch;
        double t = t1 + (delay > 0.0 ? delay : 0.0);
        wake[a] = t < death[a] - WAKE_TIE_S ? t : INFINITY;   /* (cull.WAKE_TIE_S) */
    }
}

/* A block's wake-up times and rays from the minima (see cull_block). */
static int64_t finish_block(double *restrict data, int64_t stride, const int64_t *restrict due,
                            int64_t k, double **w, double t0, double t1, double v,
                            double margin, double radius, double lookahead,
                            int64_t *restrict out_i, double *restrict out_f,
                            int64_t out_stride, int64_t m)
{
    double *restrict check = data + CHECK_T * stride;
    double r2 = radius * radius;
    double *restrict wake = w[WAKE];
    const double *restrict death = w[DEATH_T];
    wake_times(k, t1, v, margin, radius, t1 - t0, w[LA2], w[H2], w[W2], w[U1], w[S1], w[LEN],
               w[CORE], w[U0], w[K1], death, wake);
    for (int64_t a = 0; a < k; a++) {
        check[due[a]] = wake[a];
        if (w[G2][a] <= r2 && death[a] > t0) {
            double s0 = w[S0][a], s1 = w[S1][a];
            out_i[m] = due[a];
            out_i[out_stride + m] = (int64_t)w[EMITTER][a];
            out_f[m] = s0;
            out_f[out_stride + m] = s1;
            for (int c = 0; c < 3; c++) {        /* o + s·d, as numpy: the product first */
                out_f[(2 + c) * out_stride + m] = w[OX + c][a] + s0 * w[DX + c][a];
                out_f[(5 + c) * out_stride + m] = w[OX + c][a] + s1 * w[DX + c][a];
            }
            m++;
        }
    }
    return m;
}

/* What the chunks of one cull share (the grid's start and order built once, read only) and
   each thread's scratch (slot h of each array). */
typedef struct {
    double *data;
    int64_t stride, n;
    Grid grid;
    uint64_t group_mask;
    double t0, t1, v, margin, radius, lookahead;
    int64_t block, row, chunks, buckets_plus;
    int64_t *due, *perm, *key, *count, *stamps, *cands;
    double *work;
    int64_t *out_i;
    double *out_f;
    int64_t rays[MAX_CHUNKS];
} Cull;

/* Chunk c: the particles stored in [chunk_start(c), chunk_start(c + 1)), in blocks of the
   ones due, their rays written from that same column of out_i / out_f on (a chunk has no
   more rays than particles, so the chunks' rays never overlap). */
static void cull_chunk(void *arg, int64_t c, int64_t h)
{
    Cull *j = arg;
    int64_t lo = chunk_start(j->n, c, j->chunks), hi = chunk_start(j->n, c + 1, j->chunks);
    int64_t nd = j->grid.n, block = j->block;
    Grid grid = j->grid;
    grid.stamp = j->stamps + h * nd;
    grid.cand = j->cands + h * nd;
    for (int64_t e = 0; e < nd; e++) grid.stamp[e] = -1;
    grid.tag = 0;
    int64_t *due = j->due + h * block, *perm = j->perm + h * block, *key = j->key + h * block;
    int64_t *count = j->count + h * j->buckets_plus;
    double *work = j->work + h * WORK_ROWS * j->row;
    int64_t *out_i = j->out_i + lo;
    double *out_f = j->out_f + lo;
    const double *check = j->data + CHECK_T * j->stride;      /* (written by cull_block) */
    int64_t m = 0, k = 0;
    for (int64_t i = lo; i < hi; i++) {        /* branch-free: ~1 in 5 is due, at random */
        due[k] = i;
        k += check[i] <= j->t1;
        if (k == block || (i == hi - 1 && k > 0)) {
            m = cull_block(j->data, j->stride, due, k, &grid, j->group_mask, j->t0, j->t1,
                           j->v, j->margin, j->radius, j->lookahead, work, j->row, perm, key,
                           count, out_i, out_f, j->stride, m);
            k = 0;
        }
    }
    j->rays[c] = m;
}

/* cull.window: the particles due (CHECK_T <= t1) in blocks of `block`, the drones in a grid
   (cells of side `cell`, `mask` + 1 buckets), a block's particles in `group_mask` + 1 groups
   by cell; out_i: rows, emitter (2 rows of stride); out_f: s_start, s_end, start (3), end
   (3). The storage is cut into `chunks` (<= MAX_CHUNKS) run on up to `threads` threads (see
   team_run): a particle's outcome depends on itself and the drones alone (a block's group
   may query more drones than a particle needs, which its minima never mind), so the rays
   and wake-up times are those of one pass in storage order. Scratch, one slot per thread:
   due, perm, key (block each), count (group_mask + 2), work (WORK_ROWS rows of stride `row`
   >= block); the grid's start (mask + 2) and order (n_drones), then stamp and cand
   (n_drones each) per thread. */
int64_t cull_window(double *restrict data, int64_t stride, int64_t n,
                    const double *restrict centres, int64_t centre_stride, int64_t n_drones,
                    double t0, double t1, double v, double margin, double radius,
                    double lookahead, double cell, int64_t mask, int64_t group_mask,
                    int64_t block, int64_t row,
                    int64_t *restrict due, int64_t *restrict perm, int64_t *restrict key,
                    int64_t *restrict count, double *restrict work, int64_t *restrict grid_i,
                    int64_t *restrict out_i, double *restrict out_f, int64_t chunks,
                    int64_t threads)
{
    if (n <= 0) return 0;
    chunks = chunks < 1 ? 1 : chunks > MAX_CHUNKS ? MAX_CHUNKS : chunks;
    chunks = chunks < n ? chunks : n;
    Cull j = {data, stride, n,
              {centres, centre_stride, n_drones, 1.0 / cell, (uint64_t)mask, grid_i,
               grid_i + mask + 2, grid_i + mask + 2 + n_drones,
               grid_i + mask + 2 + 2 * n_drones, 0},
              (uint64_t)group_mask, t0, t1, v, margin, radius, lookahead, block, row, chunks,
              group_mask + 2, due, perm, key, count, grid_i + mask + 2 + n_drones,
              grid_i + mask + 2 + n_drones + (threads > 1 ? threads : 1) * n_drones, work,
              out_i, out_f, {0}};
    grid_build(&j.grid);
    team_run(cull_chunk, &j, chunks, threads > 1 ? threads : 1);
    int64_t m = j.rays[0];
    for (int64_t c = 1; c < chunks; c++) {      /* the chunks' rays one after another */
        int64_t from = chunk_start(n, c, chunks), rays = j.rays[c];
        if (rays > 0 && from != m) {
            for (int r = 0; r < 2; r++)
                memmove(out_i + r * stride + m, out_i + r * stride + from, 8 * (size_t)rays);
            for (int r = 0; r < 8; r++)
                memmove(out_f + r * stride + m, out_f + r * stride + from, 8 * (size_t)rays);
        }
        m += rays;
    }
    return m;
}

/* particles.disc_and_directions, element by element (libm's log1p, sin and cos), for the
   rotors [i0, i1) of k */
static void emit_disc_rotors(int64_t i0, int64_t i1, int64_t k, int64_t per,
                             const double *restrict u, double prop_radius, double sigma,
                             double neg_tail, double two_pi, double *restrict body,
                             double *restrict inv_cos)
{
    const double *u0 = u, *u1 = u + k * per, *u2 = u + 2 * k * per, *u3 = u + 3 * k * per;
    for (int64_t i = i0; i < i1; i++) {
        double *b = body + i * 6 * per;          /* (3, 2, per) of rotor i */
        for (int64_t p = 0; p < per; p++) {
            int64_t e = i * per + p;
            double r0 = sqrt(u0[e]) * prop_radius;
            double r1 = sigma * sqrt(-2.0 * log1p(neg_tail * u1[e]));
            double a0 = two_pi * u2[e], a1 = two_pi * u3[e];
            b[p] = r0 * cos(a0);
            b[per + p] = r1 * cos(a1);
            b[2 * per + p] = r0 * sin(a0);
            b[3 * per + p] = r1 * sin(a1);
            b[4 * per + p] = 0.0;
            b[5 * per + p] = -1.0;
            inv_cos[e] = sqrt(1.0 + r1 * r1);
        }
    }
}

typedef struct {
    int64_t k, per, chunks;
    const double *u;
    double prop_radius, sigma, neg_tail, two_pi;
    double *body, *inv_cos;
} Disc;

static void disc_chunk(void *arg, int64_t c, int64_t h)
{
    (void)h;
    Disc *j = arg;
    emit_disc_rotors(chunk_start(j->k, c, j->chunks), chunk_start(j->k, c + 1, j->chunks),
                     j->k, j->per, j->u, j->prop_radius, j->sigma, j->neg_tail, j->two_pi,
                     j->body, j->inv_cos);
}

/* emit_disc_rotors for all k rotors, in `chunks` of rotors on up to `threads` threads (each
   element is computed alone: the same numbers however they are run) */
void emit_disc(int64_t k, int64_t per, const double *restrict u, double prop_radius,
               double sigma, double neg_tail, double two_pi, double *restrict body,
               double *restrict inv_cos, int64_t chunks, int64_t threads)
{
    chunks = chunks < 1 ? 1 : chunks > MAX_CHUNKS ? MAX_CHUNKS : chunks;
    chunks = chunks < k ? chunks : (k > 0 ? k : 1);
    Disc j = {k, per, chunks, u, prop_radius, sigma, neg_tail, two_pi, body, inv_cos};
    team_run(disc_chunk, &j, chunks, threads > 1 ? threads : 1);
}

/* particles.particle_columns into out (N_FIELDS rows of stride out_stride), for the rotors
   [i0, i1) of k */
WIDEST static void emit_columns_rotors(int64_t i0, int64_t i1, int64_t per,
                  const double *restrict world,
                  const double *restrict inv_cos, const double *restrict hubs,
                  const double *restrict thrust, const double *restrict drone,
                  const double *restrict drone_thrust, const double *restrict birth,
                  double birth_step, double speed_factor, double inv_2rhoA, double decay,
                  double core_factor, double inv_rate, double lifetime, double profile,
                  double *restrict out, int64_t out_stride)
{
    /* one pointer per field row, none aliasing another or the inputs */
    double *restrict ox = out + OX * out_stride, *restrict oy = out + OY * out_stride;
    double *restrict oz = out + OZ * out_stride, *restrict dx = out + DX * out_stride;
    double *restrict dy = out + DY * out_stride, *restrict dz = out + DZ * out_stride;
    double *restrict od = out + OD * out_stride, *restrict oo = out + OO * out_stride;
    double *restrict one = out + ONE * out_stride, *restrict u0r = out + U0 * out_stride;
    double *restrict corer = out + CORE * out_stride, *restrict qr = out + Q * out_stride;
    double *restrict core2r = out + CORE2 * out_stride;
    double *restrict core_tr = out + CORE_T * out_stride;
    double *restrict emitter = out + EMITTER * out_stride;
    double *restrict momentumr = out + MOMENTUM * out_stride;
    double *restrict birth_t = out + BIRTH_T * out_stride;
    double *restrict death_t = out + DEATH_T * out_stride;
    double *restrict check_t = out + CHECK_T * out_stride;
    double *restrict fate = out + FATE * out_stride;
    double *restrict birth_steps = out + BIRTH_STEP * out_stride;
    for (int64_t i = i0; i < i1; i++) {
        double speed0 = speed_factor * sqrt(thrust[i] * inv_2rhoA);
        double core_axis = decay * sqrt(drone_thrust[i] * core_factor) / speed0;
        /* with the speed profile: the axis's reach in the lifetime (particles.distance_at) */
        double reach = distance_at(lifetime, speed0, core_axis, 2.0 * speed0 * core_axis,
                                   core_axis * core_axis, core_axis / speed0);
        double momentum = thrust[i] * inv_rate, emitted_by = drone[i];
        double hx = hubs[3 * i], hy = hubs[3 * i + 1], hz = hubs[3 * i + 2];
        /* (3, 2, per) of rotor i: the offsets and the directions along x, y and z */
        const double *restrict wox = world + i * 6 * per, *restrict wdx = wox + per;
        const double *restrict woy = wox + 2 * per, *restrict wdy = wox + 3 * per;
        const double *restrict woz = wox + 4 * per, *restrict wdz = wox + 5 * per;
        const double *restrict ic = inv_cos + i * per, *restrict born = birth + i * per;
        int64_t e0 = i * per;
        for (int64_t p = 0; p < per; p++) {
            int64_t e = e0 + p;
            /* the self-similar speed profile (params.speed_profile): core length f·s_c */
            double core = profile > 0.0 ? core_axis * exp(-(ic[p] * ic[p] - 1.0) * profile)
                                        : core_axis;
            double q = 2.0 * speed0 * core, core2 = core * core, core_t = core / speed0;
            double hr = reach > core ? reach : core;             /* time_to_travel(reach) */
            double life = profile > 0.0
                ? (reach < core ? reach : core) / speed0 + (hr * hr - core2) / q : lifetime;
            double o0 = wox[p] + hx, o1 = woy[p] + hy, o2 = woz[p] + hz;
            double d0 = wdx[p] / ic[p], d1 = wdy[p] / ic[p], d2 = wdz[p] / ic[p];
            ox[e] = o0;
            oy[e] = o1;
            oz[e] = o2;
            dx[e] = d0;
            dy[e] = d1;
            dz[e] = d2;
            od[e] = o0 * d0 + o1 * d1 + o2 * d2;
            oo[e] = o0 * o0 + o1 * o1 + o2 * o2;
            one[e] = 1.0;
            u0r[e] = speed0;
            corer[e] = core;
            qr[e] = q;
            core2r[e] = core2;
            core_tr[e] = core_t;
            emitter[e] = emitted_by;
            momentumr[e] = momentum * ic[p];
            /* where the straight path meets the ground plane, and when (time_to_travel) */
            double s = (o2 > 0.0 ? o2 : 0.0) / (-d2 > 1e-9 ? -d2 : 1e-9);
            double hi = s > core ? s : core;
            double t_ground = (s < core ? s : core) / speed0 + (hi * hi - core * core) / q;
            birth_t[e] = born[p];
            death_t[e] = born[p] + (t_ground < life ? t_ground : life);
            check_t[e] = born[p];
            fate[e] = t_ground < life ? GROUNDS : EXPIRES;
            birth_steps[e] = birth_step;
        }
    }
}

typedef struct {
    int64_t k, per, chunks;
    const double *world, *inv_cos, *hubs, *thrust, *drone, *drone_thrust, *birth;
    double birth_step, speed_factor, inv_2rhoA, decay, core_factor, inv_rate, lifetime,
        profile;
    double *out;
    int64_t out_stride;
} Columns;

static void columns_chunk(void *arg, int64_t c, int64_t h)
{
    (void)h;
    Columns *j = arg;
    emit_columns_rotors(chunk_start(j->k, c, j->chunks), chunk_start(j->k, c + 1, j->chunks),
                        j->per, j->world, j->inv_cos, j->hubs, j->thrust, j->drone,
                        j->drone_thrust, j->birth, j->birth_step, j->speed_factor,
                        j->inv_2rhoA, j->decay, j->core_factor, j->inv_rate, j->lifetime,
                        j->profile, j->out, j->out_stride);
}

/* emit_columns_rotors for all k rotors, in `chunks` of rotors on up to `threads` threads */
void emit_columns(int64_t k, int64_t per, const double *restrict world,
                  const double *restrict inv_cos, const double *restrict hubs,
                  const double *restrict thrust, const double *restrict drone,
                  const double *restrict drone_thrust, const double *restrict birth,
                  double birth_step, double speed_factor, double inv_2rhoA, double decay,
                  double core_factor, double inv_rate, double lifetime, double profile,
                  double *restrict out, int64_t out_stride, int64_t chunks, int64_t threads)
{
    chunks = chunks < 1 ? 1 : chunks > MAX_CHUNKS ? MAX_CHUNKS : chunks;
    chunks = chunks < k ? chunks : (k > 0 ? k : 1);
    Columns j = {k, per, chunks, world, inv_cos, hubs, thrust, drone, drone_thrust, birth,
                 birth_step, speed_factor, inv_2rhoA, decay, core_factor, inv_rate, lifetime,
                 profile, out, out_stride};
    team_run(columns_chunk, &j, chunks, threads > 1 ? threads : 1);
}

/* ParticleSystem._emit's whole emission from k rotors (drone[i], rotor[i]), per particles
   each, in one call: each rotor's hub and attitude from its drone's row of the fleet's state
   (position 0..2, quaternion xyzw 3..6, rows of stride state_stride), its body-frame position
   rotor_body (n, 4, 3) and thrust (n, 4) (the drone's jet: the sum of its four), the birth
   times t0 + period·b from the draws b (k·per, rewritten in place), then
   particles.disc_and_directions on the draws u (4, k, per) (emit_disc), the attitude product
   and particles.particle_columns (emit_columns) into out, those two in `chunks` of rotors on up
   to `threads` threads. work: scratch of 13·k·per + 6·k. */
void emit_rotors(int64_t k, int64_t per, const int64_t *restrict drone,
                 const int64_t *restrict rotor, const double *restrict state,
                 int64_t state_stride, const double *restrict rotor_body,
                 const double *restrict thrust, const double *restrict u,
                 double *restrict birth, double t0, double period, double birth_step,
                 double speed_factor, double inv_2rhoA, double decay, double core_factor,
                 double prop_radius, double sigma, double neg_tail, double two_pi,
                 double inv_rate, double lifetime, double profile, double *restrict work,
                 double *restrict out, int64_t out_stride, int64_t chunks, int64_t threads)
{
    int64_t kp = k * per;
    double *restrict body = work, *restrict inv_cos = work + 6 * kp;
    double *restrict world = work + 7 * kp, *restrict hubs = work + 13 * kp;
    double *restrict thr = hubs + 3 * k, *restrict emitted_by = thr + k;
    double *restrict drone_thrust = emitted_by + k;
    for (int64_t e = 0; e < kp; e++) birth[e] = t0 + period * birth[e];
    emit_disc(k, per, u, prop_radius, sigma, neg_tail, two_pi, body, inv_cos, chunks, threads);
    for (int64_t i = 0; i < k; i++) {
        int64_t j = drone[i];
        const double *s = state + j * state_stride, *b = rotor_body + 12 * j + 3 * rotor[i];
        const double *t = thrust + 4 * j;
        double r[9];
        rotmat(s + 3, r);
        for (int c = 0; c < 3; c++)             /* pos + R·b, as numpy: the product first */
            hubs[3 * i + c] = s[c] + (r[3 * c] * b[0] + r[3 * c + 1] * b[1]
                                      + r[3 * c + 2] * b[2]);
        thr[i] = t[rotor[i]];
        emitted_by[i] = (double)j;
        drone_thrust[i] = t[0] + t[1] + t[2] + t[3];
        /* the body-frame offsets and directions (3, 2·per) turned to the world frame */
        const double *restrict bi = body + i * 6 * per;
        double *restrict wi = world + i * 6 * per;
        for (int c = 0; c < 3; c++)
            for (int64_t col = 0; col < 2 * per; col++)
                wi[c * 2 * per + col] = r[3 * c] * bi[col] + r[3 * c + 1] * bi[2 * per + col]
                                        + r[3 * c + 2] * bi[4 * per + col];
    }
    emit_columns(k, per, world, inv_cos, hubs, thr, emitted_by, drone_thrust, birth,
                 birth_step, speed_factor, inv_2rhoA, decay, core_factor, inv_rate, lifetime,
                 profile, out, out_stride, chunks, threads);
}

/* the rays' outcome, as system.py computes it in numpy (hits.rotor_disc_of,
   hits.rotor_impulse_Ns, hits.absorbed_impulse_Ns and hits.per_drone): for each ray a
   (storage order) that struck a body (uid >= 0) the particle at rows[a] is absorbed
   (DEATH_T, CHECK_T, FATE := -inf, inf, ABSORBED); if the body is a drone (drone_of[uid] >= 0)
   its impulse at the hit point (k rows of 3) is summed into that drone's impulse and moment
   (n, 3) and hits (n). The drones' state is the fleet's rows (position 0..2, quaternion xyzw
   3..6, angular velocity 10..12, stride state_stride), their velocities vel (stride
   vel_stride). When rotor_model is set, a hit within a rotor disc (hubs pos + R·rotor_body
   (n, 4, 3), axis R's third column, disc radius² disc_r2 (n), as ParticleSystem._discs makes
   them) gives the rotor's thrust change, -gain·v_i·m·sign·axis with v_i = sqrt(T/(2ρA)) from
   the rotor's thrust (n, 4) and inv_2rhoA (n) (sign +1 when the particle flows into the disc
   from above); any other hit the absorbed momentum m·(v_particle - v_point). tally: drone
   hits, ground, other bodies. */
void absorb(int64_t k, const int64_t *restrict uid, const double *restrict hit,
            const int64_t *restrict rows, const double *restrict end,
            const double *restrict s_end, const int64_t *restrict drone_of, int64_t n_uids,
            int64_t ground, double *restrict data, int64_t stride, int64_t n_drones,
            const double *restrict state, int64_t state_stride, const double *restrict vel,
            int64_t vel_stride, double *restrict impulse, double *restrict moment,
            int64_t *restrict count, int64_t *restrict tally, int64_t rotor_model,
            const double *restrict rotor_body, const double *restrict thrust,
            const double *restrict inv_2rhoA, const double *restrict disc_r2, double gain)
{
    for (int64_t j = 0; j < 3 * n_drones; j++) impulse[j] = moment[j] = 0.0;
    for (int64_t j = 0; j < n_drones; j++) count[j] = 0;
    tally[0] = tally[1] = tally[2] = 0;
    for (int64_t a = 0; a < k; a++) {
        if (uid[a] < 0) continue;
        int64_t row = rows[a];
        data[DEATH_T * stride + row] = -INFINITY;
        data[CHECK_T * stride + row] = INFINITY;
        data[FATE * stride + row] = ABSORBED;
        int64_t j = uid[a] < n_uids ? drone_of[uid[a]] : -1;
        if (j < 0) {
            tally[uid[a] == ground ? 1 : 2] += 1;
            continue;
        }
        tally[0] += 1;
        double d[3], x[3], r[3], w[3], v[3], p[3];
        for (int c = 0; c < 3; c++) {
            d[c] = data[(DX + c) * stride + row];
            x[c] = hit[3 * a + c];
        }
        /* the distance travelled at the hit point gives the particle's speed and mass there */
        double back = (end[a] - x[0]) * d[0] + (end[k + a] - x[1]) * d[1];
        back = back + (end[2 * k + a] - x[2]) * d[2];
        double s_hit = s_end[a] - back;
        double core = data[CORE * stride + row], momentum = data[MOMENTUM * stride + row];
        double ratio = core / (s_hit > 1e-12 ? s_hit : 1e-12);          /* speed_at */
        double mass = momentum / (data[U0 * stride + row] * (ratio < 1.0 ? ratio : 1.0));
        const double *sj = state + j * state_stride;
        for (int c = 0; c < 3; c++) {
            r[c] = x[c] - sj[c];
            w[c] = sj[10 + c];
        }
        double wr[3] = {w[1] * r[2] - w[2] * r[1], w[2] * r[0] - w[0] * r[2],
                        w[0] * r[1] - w[1] * r[0]};
        for (int c = 0; c < 3; c++) {
            v[c] = vel[j * vel_stride + c] + wr[c];
            p[c] = momentum * d[c] - mass * v[c];
        }
        if (rotor_model) {
            double rot[9];
            rotmat(sj + 3, rot);
            double n_ax[3] = {rot[2], rot[5], rot[8]};
            int64_t disc = -1;
            for (int64_t q = 0; q < 4 && disc < 0; q++) {
                const double *b = rotor_body + 12 * j + 3 * q;
                double e[3];
                for (int c = 0; c < 3; c++)     /* x - (pos + R·b), the product first */
                    e[c] = x[c] - (sj[c] + (rot[3 * c] * b[0] + rot[3 * c + 1] * b[1]
                                            + rot[3 * c + 2] * b[2]));
                double along = e[0] * n_ax[0] + e[1] * n_ax[1] + e[2] * n_ax[2];
                if (e[0] * e[0] + e[1] * e[1] + e[2] * e[2] - along * along <= disc_r2[j])
                    disc = q;
            }
            if (disc >= 0) {
                /* p currently holds the relative momentum m·(v_particle - v_point) */
                double inflow = p[0] * n_ax[0] + p[1] * n_ax[1] + p[2] * n_ax[2];
                double t = thrust[4 * j + disc];
                double v_i = sqrt((t > 0.0 ? t : 0.0) * inv_2rhoA[j]);
                double loss = -(gain * v_i) * mass * (inflow < 0.0 ? 1.0 : -1.0);
                for (int c = 0; c < 3; c++) p[c] = loss * n_ax[c];
            }
        }
        double rp[3] = {r[1] * p[2] - r[2] * p[1], r[2] * p[0] - r[0] * p[2],
                        r[0] * p[1] - r[1] * p[0]};
        for (int c = 0; c < 3; c++) {
            impulse[3 * j + c] += p[c];
            moment[3 * j + c] += rp[c];
        }
        count[j] += 1;
    }
}

/* Particles.compact: drop the particles dead at t (death <= t), counting them by fate; the
   live ones stored last move into the holes, in the order of Particles.remove */
int64_t compact(double *restrict data, int64_t stride, int64_t n, double t,
                int64_t *restrict dead, int64_t *restrict src, int64_t *restrict counts)
{
    const double *death = data + DEATH_T * stride, *fate = data + FATE * stride;
    int64_t m = 0;
    for (int64_t i = 0; i < n; i++) {          /* branch-free (dead has room for n) */
        dead[m] = i;
        m += death[i] <= t;
    }
    if (m == 0) return n;
    for (int64_t a = 0; a < m; a++) counts[(int64_t)fate[dead[a]]] += 1;
    int64_t new_n = n - m, holes = 0;
    while (holes < m && dead[holes] < new_n) holes++;     /* dead[0, holes) are the holes */
    int64_t b = holes, h = 0;
    for (int64_t i = new_n; i < n && h < holes; i++) {     /* the live ones at >= new_n */
        if (b < m && dead[b] == i) { b++; continue; }
        src[h++] = i;
    }
    for (int q = 0; q < N_FIELDS; q++) {
        double *row = data + q * stride;
        for (int64_t a = 0; a < holes; a++) row[dead[a]] = row[src[a]];
    }
    return new_n;
}
