/* A primal-dual interior-point solver for the MPC's stage-structured QP, with a Riccati recursion.

   The QP (one SQP step of planner.nlp's NLP, in the step v_k = (dx_k, du_k) of every stage k = 0..N):

     min  sum_k 1/2 v_k' H_k v_k + h_k' v_k
     s.t. dx_{k+1} = A_k dx_k + B_k du_k + c_k           (k < N)
          dx_0 = x0                                      (fixed)
          lg_k <= G_k dx_k <= ug_k                       (k >= 1; rows on the state only)
          lb_k <= v_k <= ub_k                            (k >= 1 every entry, k = 0 the inputs)

   Infinite bounds are no rows at all. The iterates satisfy the dynamics from the start (a roll-out of
   c_k from x0), so every search direction has homogeneous dynamics and dx_0 = 0: each Newton step is
   the equality-constrained LQ problem with the barrier's curvature added, solved by a backward Riccati
   recursion over the stages and a forward roll-out. Mehrotra's predictor-corrector, one step length
   for the primal and the dual variables. Convergence: the stationarity, inequality and complementarity
   residuals (max norms, the last the mean of s lam) below their tolerances.

   Sizes are compile-time constants (NX states, NU inputs, NG general rows per stage, NN stages; NX, NU,
   NG multiples of 4), so the small dense loops unroll into vector registers. Multipliers come out in
   CasADi's convention: lam > 0 where an upper bound is active, < 0 at a lower one, and pi_k is the
   multiplier of x_{k+1} - A_k x_k - B_k u_k - c_k = 0 in the Lagrangian f + pi'(...) (the sign of
   CasADi's gap row z_{k+1} - F(z_k, w_k)). Not thread-safe: one solve at a time per process (the
   work space is static).
*/
#include <math.h>
#include <string.h>

#ifndef NX
#define NX 8
#endif
#ifndef NU
#define NU 4
#endif
#ifndef NG
#define NG 8
#endif
#ifndef NN
#define NN 20
#endif
#define NV (NX + NU)
#define NB (NG + NV) /* base rows per stage: the general rows, then the entries of v */

#if NX % 4 || NU % 4 || NG % 4
#error "NX, NU and NG must be multiples of 4"
#endif

/* GCC/Clang vector extensions: four doubles (one AVX register with -march=native, two SSE or NEON
   registers elsewhere) */
typedef double v4 __attribute__((vector_size(32)));
static inline v4 ld4(const double *p) { v4 x; memcpy(&x, p, sizeof x); return x; }
static inline void st4(double *p, v4 x) { memcpy(p, &x, sizeof x); }
static inline v4 bc4(double a) { v4 x = {a, a, a, a}; return x; }

/* c[0:n] (+)= sum_i a[i] B[i][0:n] (B's rows ldb apart), accumulated in registers; n <= 12 */
static inline __attribute__((always_inline)) void
rowacc(int n, int m, const double *a, const double *B, int ldb, double *c, int add) {
    v4 acc[3];
    for (int t = 0; t < n / 4; ++t) acc[t] = add ? ld4(c + 4 * t) : bc4(0.0);
    for (int i = 0; i < m; ++i) {
        v4 ai = bc4(a[i]);
        for (int t = 0; t < n / 4; ++t) acc[t] += ai * ld4(B + i * ldb + 4 * t);
    }
    for (int t = 0; t < n / 4; ++t) st4(c + 4 * t, acc[t]);
}

/* y[0:n] += a x[0:n] for n a multiple of 4 */
static inline void axpy4(int n, double a, const double *x, double *y) {
    for (int i = 0; i < n; i += 4) st4(y + i, ld4(y + i) + bc4(a) * ld4(x + i));
}

/* u = -M_uu^-1 m with M_uu = L L' (forward then backward substitution) */
static inline void chol_solve_neg(const double L[NU][NU], const double *Ld, const double *m, double *u) {
    double y[NU];
    for (int r = 0; r < NU; ++r) {
        double s = m[r];
        for (int i = 0; i < r; ++i) s -= L[r][i] * y[i];
        y[r] = s * Ld[r];
    }
    for (int r = NU - 1; r >= 0; --r) {
        double s = y[r];
        for (int i = r + 1; i < NU; ++i) s -= L[i][r] * u[i];
        u[r] = s * Ld[r];
    }
    for (int r = 0; r < NU; ++r) u[r] = -u[r];
}

/* min and max without fmin's NaN rules, so that they compile to one instruction */
static inline double mn(double a, double b) { return a < b ? a : b; }
static inline double mx(double a, double b) { return a > b ? a : b; }

typedef struct {
    double AB[NN][NX][NV];     /* [A_k B_k] */
    double ABt[NN][NV][NX];    /* its transpose */
    double Gt[NN + 1][NX][NG]; /* G_k transposed */
    double P[NN + 1][NX][NX];  /* cost-to-go Hessians */
    double p[NN + 1][NX];      /* cost-to-go gradients */
    double Mux[NN][NU][NX];    /* input-state block of the stage's Hessian with the cost-to-go */
    double L[NN][NU][NU];      /* Cholesky factor of its input block M_uu */
    double Ld[NN][NU];         /* the reciprocals of L's diagonal */
    double KT[NN][NX][NU];     /* the feedback -M_uu^-1 Mux, transposed */
    double kf[NN][NU];         /* the feed-forward -M_uu^-1 m_u */
    double Ht[NN + 1][NV][NV]; /* the barrier-augmented stage Hessians */
    double gt[NN + 1][NV];     /* the LQ step's gradients */
} Work;

/* The inequalities: per stage, side 0 the lower bounds, side 1 the upper ones, of every base row
   (value a'v: G x for a general row, an entry of v for a box row). A row that does not exist has
   on = 0, s = 1, lam = 0 and never moves. Flat loops over all MR of them vectorise. */
#define MR ((NN + 1) * 2 * NB)
typedef double RowArray[NN + 1][2][NB];
static RowArray S, LAM, BND, ON, RP, RC, DS, DL, IS, VAL, TMP;
#define FLAT(a) (&(a)[0][0][0])

static Work work;

/* av = [G_k x; v]: the value of every base row of stage k */
static inline void row_values(int k, const double *v, double *av) {
    if (k > 0)
        rowacc(NG, NX, v, &work.Gt[k][0][0], NG, av, 0);
    else
        memset(av, 0, sizeof(double) * NG);
    memcpy(av + NG, v, sizeof(double) * NV);
}

/* VAL = the value of every row of every stage at v, with its side's sign (+ lower, - upper) */
static void signed_values(double v[NN + 1][NV]) {
    for (int k = 0; k <= NN; ++k) {
        row_values(k, v[k], VAL[k][0]);
        for (int j = 0; j < NB; ++j) VAL[k][1][j] = -VAL[k][0][j];
    }
}

/* acc += [G_k' w_g; w_v] for row weights w [NB] */
static inline void row_accumulate(int k, const double *G, const double *w, double *acc) {
    if (k > 0) rowacc(NX, NG, w, G + k * NG * NX, NX, acc, 1);
    for (int i = 0; i < NV; ++i) acc[i] += w[NG + i];
}

/* Backward Riccati factorization of the LQ step (Ht, AB) with dx_0 = 0. Returns 0, or 1 when an
   input block is not positive definite. */
static int factorize(void) {
    for (int r = 0; r < NX; ++r) memcpy(work.P[NN][r], work.Ht[NN][r], sizeof(double) * NX);
    for (int k = NN - 1; k >= 0; --k) {
        double PAB[NX][NV], M[NV][NV];
        for (int r = 0; r < NX; ++r) rowacc(NV, NX, work.P[k + 1][r], &work.AB[k][0][0], NV, PAB[r], 0);
        memcpy(M, work.Ht[k], sizeof M);
        for (int r = 0; r < NV; ++r) rowacc(NV, NX, work.ABt[k][r], &PAB[0][0], NV, M[r], 1);
        /* M_uu = L L' (Cholesky); W = L^-1 Mux and K = -L^-T W by substitution, row by row */
        double (*L)[NU] = work.L[k];
        for (int r = 0; r < NU; ++r)
            for (int c = 0; c <= r; ++c) {
                double s = M[NX + r][NX + c];
                for (int i = 0; i < c; ++i) s -= L[r][i] * L[c][i];
                if (r == c) {
                    if (!(s > 1e-12)) return 1;
                    L[r][r] = sqrt(s);
                    work.Ld[k][r] = 1.0 / L[r][r];
                } else {
                    L[r][c] = s / L[c][c];
                }
            }
        for (int r = 0; r < NU; ++r) memcpy(work.Mux[k][r], &M[NX + r][0], sizeof(double) * NX);
        double W[NU][NX], K[NU][NX];
        for (int r = 0; r < NU; ++r) {
            double col[NU];
            for (int i = 0; i < r; ++i) col[i] = -L[r][i];
            memcpy(W[r], work.Mux[k][r], sizeof(double) * NX);
            for (int i = 0; i < r; ++i) axpy4(NX, col[i], W[i], W[r]);
            for (int c = 0; c < NX; ++c) W[r][c] *= work.Ld[k][r];
        }
        for (int r = NU - 1; r >= 0; --r) {
            for (int c = 0; c < NX; ++c) K[r][c] = -W[r][c];
            for (int i = r + 1; i < NU; ++i) axpy4(NX, -L[i][r], K[i], K[r]);
            for (int c = 0; c < NX; ++c) K[r][c] *= work.Ld[k][r];
        }
        for (int c = 0; c < NX; ++c)
            for (int r = 0; r < NU; ++r) work.KT[k][c][r] = K[r][c];
        if (k == 0) break;
        /* P_k = M_xx - W'W (the Schur complement as a difference of squares) */
        for (int r = 0; r < NX; ++r) {
            double col[NU];
            for (int i = 0; i < NU; ++i) col[i] = -W[i][r];
            memcpy(work.P[k][r], M[r], sizeof(double) * NX);
            rowacc(NX, NU, col, &W[0][0], NX, work.P[k][r], 1);
        }
    }
    return 0;
}

/* The LQ step for the gradients gt: dv (dx_0 = 0, homogeneous dynamics) and the new pi (CasADi's sign). */
static void back_solve(double dv[NN + 1][NV], double pi[NN][NX]) {
    memcpy(work.p[NN], work.gt[NN], sizeof(double) * NX);
    for (int k = NN - 1; k >= 0; --k) {
        double m[NV];
        memcpy(m, work.gt[k], sizeof m);
        rowacc(NV, NX, work.p[k + 1], &work.AB[k][0][0], NV, m, 1);
        chol_solve_neg(work.L[k], work.Ld[k], m + NX, work.kf[k]);
        if (k == 0) break;
        memcpy(work.p[k], m, sizeof(double) * NX);
        rowacc(NX, NU, work.kf[k], &work.Mux[k][0][0], NX, work.p[k], 1);
    }
    memset(dv, 0, sizeof(double) * (NN + 1) * NV);
    for (int k = 0; k < NN; ++k) {
        memcpy(dv[k] + NX, work.kf[k], sizeof(double) * NU);
        rowacc(NU, NX, dv[k], &work.KT[k][0][0], NU, dv[k] + NX, 1);
        rowacc(NX, NV, dv[k], &work.ABt[k][0][0], NX, dv[k + 1], 0);
        double q[NX];
        memcpy(q, work.p[k + 1], sizeof q);
        rowacc(NX, NX, dv[k + 1], &work.P[k + 1][0][0], NX, q, 1); /* P symmetric */
        for (int r = 0; r < NX; ++r) pi[k][r] = -q[r];           /* the LQ's costate is -pi */
    }
}

/* opts: [iter_max, tol_stat, tol_ineq, tol_comp, mu0]; info out: [iterations, status (0 converged,
   1 iteration limit, 2 factorization failed, 3 not finite), stationarity, inequality, complementarity].
   In (row-major): H [NN+1][NV][NV] (stage NN's input block zero), h [NN+1][NV], A [NN][NX][NX],
   B [NN][NX][NU], c [NN][NX], G [NN+1][NG][NX], lg, ug [NN+1][NG], lb, ub [NN+1][NV] (stage 0's G and
   state bounds are ignored, stage NN's input ones too), x0 [NX]. Out: v [NN+1][NV], pi [NN][NX],
   lam_g [NN+1][NG], lam_v [NN+1][NV]. */
int ocp_qp_solve(const double *H, const double *h, const double *A, const double *B, const double *c,
                 const double *G, const double *lg, const double *ug, const double *lb, const double *ub,
                 const double *x0, const double *opts, double *v_out, double *pi_out, double *lam_g,
                 double *lam_v, double *info) {
    static double v[NN + 1][NV], dv[NN + 1][NV], pi[NN][NX], pin[NN][NX], rd[NN + 1][NV];
    const int iter_max = (int)opts[0];
    const double tol_stat = opts[1], tol_ineq = opts[2], tol_comp = opts[3], mu0 = opts[4];
    int count = 0;

    for (int k = 0; k < NN; ++k)
        for (int r = 0; r < NX; ++r) {
            for (int q = 0; q < NX; ++q) work.AB[k][r][q] = A[(k * NX + r) * NX + q];
            for (int q = 0; q < NU; ++q) work.AB[k][r][NX + q] = B[(k * NX + r) * NU + q];
            for (int q = 0; q < NV; ++q) work.ABt[k][q][r] = work.AB[k][r][q];
        }
    for (int k = 0; k <= NN; ++k)
        for (int j = 0; j < NG; ++j)
            for (int i = 0; i < NX; ++i) work.Gt[k][i][j] = G[(k * NG + j) * NX + i];
    /* the start: the roll-out of the dynamics from x0 with u = 0; the rows that exist */
    memset(v, 0, sizeof v);
    memset(pi, 0, sizeof pi);
    memcpy(v[0], x0, sizeof(double) * NX);
    for (int k = 0; k < NN; ++k) {
        memcpy(v[k + 1], c + k * NX, sizeof(double) * NX);
        rowacc(NX, NX, v[k], &work.ABt[k][0][0], NX, v[k + 1], 1);
    }
    for (int k = 0; k <= NN; ++k) {
        double av[NB];
        row_values(k, v[k], av);
        for (int j = 0; j < NB; ++j) {
            int exists = j < NG ? k > 0 : (j - NG < NX ? k > 0 : k < NN);
            double lo = j < NG ? lg[k * NG + j] : lb[k * NV + j - NG];
            double hi = j < NG ? ug[k * NG + j] : ub[k * NV + j - NG];
            for (int side = 0; side < 2; ++side) {
                double b = side ? hi : lo;
                int on = exists && isfinite(b);
                ON[k][side][j] = on;
                BND[k][side][j] = on ? b : 0.0;
                S[k][side][j] = on ? mx(side ? b - av[j] : av[j] - b, 1.0) : 1.0;
                LAM[k][side][j] = on ? mu0 / S[k][side][j] : 0.0;
                count += on;
            }
        }
    }
    double *s = FLAT(S), *lam = FLAT(LAM), *on = FLAT(ON), *rp = FLAT(RP), *rc = FLAT(RC), *ds = FLAT(DS),
           *dl = FLAT(DL), *is = FLAT(IS), *val = FLAT(VAL), *tmp = FLAT(TMP), *bnd = FLAT(BND);

    int it = 0, status = 1;
    double stat = INFINITY, ineq = INFINITY, comp = INFINITY;
    for (;; ++it) {
        /* residuals: rd (stationarity without the dynamics' adjoint), rp, complementarity */
        signed_values(v);
        double mu = 0.0;
        ineq = 0.0;
        for (int i = 0; i < MR; ++i) {
            /* lower: av - b - s; upper: b - av - s (bnd is stored as is, val carries the sign) */
            double sign_b = i % (2 * NB) < NB ? -bnd[i] : bnd[i];
            rp[i] = on[i] * (val[i] + sign_b - s[i]);
            ineq = mx(ineq, fabs(rp[i]));
            mu += s[i] * lam[i];
            is[i] = 1.0 / s[i];
        }
        for (int k = 0; k <= NN; ++k) {
            double w[NB];
            memcpy(rd[k], h + k * NV, sizeof(double) * NV);
            rowacc(NV, NV, v[k], H + k * NV * NV, NV, rd[k], 1); /* H symmetric */
            for (int j = 0; j < NB; ++j) w[j] = LAM[k][1][j] - LAM[k][0][j];
            row_accumulate(k, G, w, rd[k]);
            if (k == NN) memset(rd[k] + NX, 0, sizeof(double) * NU);
        }
        mu = count ? mu / count : 0.0;
        comp = mu;
        /* the stationarity residual with the adjoint of pi: +pi_{k-1} on x_k, -[A B]' pi_k */
        stat = 0.0;
        for (int k = 0; k <= NN; ++k) {
            double t[NV], npi[NX];
            memcpy(t, rd[k], sizeof t);
            if (k > 0)
                for (int r = 0; r < NX; ++r) t[r] += pi[k - 1][r];
            if (k < NN) {
                for (int r = 0; r < NX; ++r) npi[r] = -pi[k][r];
                rowacc(NV, NX, npi, &work.AB[k][0][0], NV, t, 1);
            }
            for (int r = (k == 0 ? NX : 0); r < (k < NN ? NV : NX); ++r) stat = mx(stat, fabs(t[r]));
        }
        if (!isfinite(stat) || !isfinite(mu)) { status = 3; break; }
        if (stat <= tol_stat && ineq <= tol_ineq && comp <= tol_comp) { status = 0; break; }
        if (it >= iter_max) { status = 1; break; }

        /* the barrier-augmented Hessians: H + G' diag(lam / s) G, the entries' weights on the diagonal */
        for (int i = 0; i < MR; ++i) tmp[i] = lam[i] * is[i];
        for (int k = 0; k <= NN; ++k) {
            double (*Ht)[NV] = work.Ht[k];
            memcpy(Ht, H + k * NV * NV, sizeof(double) * NV * NV);
            if (k > 0) {
                double GtS[NX][NG];
                for (int j = 0; j < NG; ++j) {
                    double sj = TMP[k][0][j] + TMP[k][1][j];
                    for (int i = 0; i < NX; ++i) GtS[i][j] = sj * work.Gt[k][i][j];
                }
                for (int r = 0; r < NX; ++r) rowacc(NX, NG, GtS[r], G + k * NG * NX, NX, Ht[r], 1);
            }
            for (int i = 0; i < NV; ++i) Ht[i][i] += TMP[k][0][NG + i] + TMP[k][1][NG + i];
        }
        if (factorize()) { status = 2; break; }

        /* predictor (sigma = 0), then the corrector with the centring and the second-order term */
        double alpha = 1.0;
        for (int pass = 0; pass < 2; ++pass) {
            double sigma_mu = 0.0;
            if (pass == 1) {
                double mu_aff = 0.0; /* a row that does not exist adds 1 x 0 */
                for (int i = 0; i < MR; ++i) mu_aff += (s[i] + alpha * ds[i]) * (lam[i] + alpha * dl[i]);
                mu_aff = count ? mu_aff / count : 0.0;
                double ratio = mu > 0.0 ? mu_aff / mu : 0.0;
                sigma_mu = ratio * ratio * ratio * mu;
            }
            for (int i = 0; i < MR; ++i) {
                rc[i] = on[i] * (s[i] * lam[i] - sigma_mu + (pass == 1 ? ds[i] * dl[i] : 0.0));
                tmp[i] = (rc[i] + lam[i] * rp[i]) * is[i];
            }
            for (int k = 0; k <= NN; ++k) {
                double w[NB];
                for (int j = 0; j < NB; ++j) w[j] = TMP[k][0][j] - TMP[k][1][j];
                memcpy(work.gt[k], rd[k], sizeof(double) * NV);
                row_accumulate(k, G, w, work.gt[k]);
            }
            back_solve(dv, pin);
            signed_values(dv);
            for (int i = 0; i < MR; ++i) {
                ds[i] = on[i] * (val[i] + rp[i]);
                dl[i] = (-rc[i] - lam[i] * ds[i]) * is[i];
                /* the largest step keeping s and lam positive: the smaller ratio, huge where neither shrinks
                   (branch-free, so that the divisions vectorise) */
                tmp[i] = mn(s[i] / mx(-ds[i], 1e-300), (lam[i] + 1.0 - on[i]) / mx(-dl[i], 1e-300)); /* off: lam 0 */
            }
            alpha = 1.0;
            for (int i = 0; i < MR; ++i) alpha = mn(alpha, tmp[i]);
        }
        alpha = mn(1.0, 0.995 * alpha);
        for (int k = 0; k <= NN; ++k)
            for (int r = (k == 0 ? NX : 0); r < NV; ++r) v[k][r] += alpha * dv[k][r];
        for (int i = 0; i < MR; ++i) {
            s[i] += alpha * ds[i];
            lam[i] += alpha * dl[i];
        }
        for (int k = 0; k < NN; ++k)
            for (int i = 0; i < NX; ++i) pi[k][i] += alpha * (pin[k][i] - pi[k][i]);
    }

    memcpy(v_out, v, sizeof v);
    memcpy(pi_out, pi, sizeof pi);
    for (int k = 0; k <= NN; ++k) {
        for (int i = 0; i < NG; ++i) lam_g[k * NG + i] = LAM[k][1][i] - LAM[k][0][i];
        for (int i = 0; i < NV; ++i) lam_v[k * NV + i] = LAM[k][1][NG + i] - LAM[k][0][NG + i];
    }
    info[0] = it;
    info[1] = status;
    info[2] = stat;
    info[3] = ineq;
    info[4] = comp;
    return status;
}
