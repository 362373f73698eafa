/* Reference loop of the paper circle in plain C: the yardstick of benchmarks/bench_kernel.py.
 *
 * The same closed loop as handeye_core/kernel.py for paper-simulation (section 4.1): pinhole
 * projection, clipped Gaussian image noise (normals drawn beforehand, as the kernel is fed them),
 * the circle target, the per-axis ADRC of eq. 12 with fal inlined, the divergence bound, a point
 * hand integrating its velocity, and the online metrics sums. No trace is kept.
 *
 *   cc -O2 -o ref_circle ref_circle.c -lm && ./ref_circle STEPS REPEAT
 * prints the best time per step in microseconds.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

typedef struct { double r, a0, d0, s0, b1, a1, d1, s1, b2, a2, d2, s2, k0, a, d, s, jh; } Gains;
typedef struct { double z1, z2, z3, u; } Axis;

static double fal_lin(double e, double a, double d, double s) {
    return e > d ? pow(e, a) : (e < -d ? -pow(-e, a) : e * s);
}

static double adrc(Axis *c, const Gains *g, double ref, double y, double h) {
    double f0 = fal_lin(c->z1 - ref, g->a0, g->d0, g->s0);
    double e = c->z2 - y;
    double f1 = fal_lin(e, g->a1, g->d1, g->s1), f2 = fal_lin(e, g->a2, g->d2, g->s2);
    double z1 = c->z1 - h * g->r * f0, z2 = c->z2 + h * (c->z3 - g->b1 * f1 + g->jh * c->u);
    double z3 = c->z3 - h * g->b2 * f2;
    c->z1 = z1; c->z2 = z2; c->z3 = z3;
    c->u = g->k0 * fal_lin(z1 - z2, g->a, g->d, g->s) - z3 / g->jh;
    return c->u;
}

static Gains gains(void) {  /* reading T1 of Table 1 (params.AxisGains defaults) */
    Gains g = {30, 0.5, 0.1, 0, 10, 0.1, 0.1, 0, 10, 0.1, 0.1, 0, 60, 0.9, 10, 0, 0.9};
    g.s0 = pow(g.d0, g.a0 - 1); g.s1 = pow(g.d1, g.a1 - 1); g.s2 = pow(g.d2, g.a2 - 1);
    g.s = pow(g.d, g.a - 1);
    return g;
}

static double run(long steps, const double *z) {
    /* camera: ZYX (80, -70, -160) deg, t = (40, 10, 1500) mm, f = 6 mm, pitch 4.9/582, 3.7/512 */
    const double D = M_PI / 180, ps = 80 * D, th = -70 * D, ph = -160 * D;
    const double cz = cos(ps), sz = sin(ps), cy = cos(th), sy = sin(th), cx = cos(ph), sx = sin(ph);
    const double R[9] = {cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx,
                         sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx,
                         -sy, cy * sx, cy * cx};
    const double T[3] = {40, 10, 1500}, fx = 6 / (4.9 / 582), fy = 6 / (3.7 / 512);
    const double dt = 1e-3, sigma = 5.0 / 3.0, clip = 5, bound = 5000, bu = 1e6;
    Gains g = gains();
    Axis ax = {0, 0, 0, 0}, ay = {0, 0, 0, 0};
    /* hand starts where the camera sees (0, 0) at depth 1500 mm: W = R^T ((0, 0, 1500) - T) */
    double c0 = -T[0], c1 = -T[1], c2 = 1500 - T[2];
    double W[3] = {R[0] * c0 + R[3] * c1 + R[6] * c2, R[1] * c0 + R[4] * c1 + R[7] * c2,
                   R[2] * c0 + R[5] * c1 + R[8] * c2};
    double sq[2] = {0, 0}, sqe[2] = {0, 0}, umax[2] = {0, 0}, tv[2] = {0, 0}, last[2] = {0, 0};
    for (long k = 0; k < steps; k++) {
        double t = k * dt;
        double zc = R[6] * W[0] + R[7] * W[1] + R[8] * W[2] + T[2];
        if (!(zc > 1e-6)) return -1;
        double px = fx * (R[0] * W[0] + R[1] * W[1] + R[2] * W[2] + T[0]) / zc;
        double py = fy * (R[3] * W[0] + R[4] * W[1] + R[5] * W[2] + T[1]) / zc;
        double nx = fmin(fmax(sigma * z[2 * (k & 4095)], -clip), clip);
        double ny = fmin(fmax(sigma * z[2 * (k & 4095) + 1], -clip), clip);
        double mx = px + nx, my = py + ny;
        double a = 0.2 * t, rx = 150 * sin(a), ry = 150 * cos(a);
        if (k == 0) { ax.z1 = ax.z2 = mx; ay.z1 = ay.z2 = my; }
        double ux = adrc(&ax, &g, rx, mx, dt), uy = adrc(&ay, &g, ry, my, dt);
        double ex = px - rx, ey = py - ry;
        if (!(fabs(px) < bound && fabs(py) < bound && fabs(ex) < bound && fabs(ey) < bound &&
              fabs(ux) < bu && fabs(uy) < bu)) return -1;
        if (t >= 10) { sqe[0] += ex * ex; sqe[1] += ey * ey; }
        sq[0] += ux * ux; sq[1] += uy * uy;
        umax[0] = fmax(umax[0], fabs(ux)); umax[1] = fmax(umax[1], fabs(uy));
        if (k) { tv[0] += fabs(ux - last[0]); tv[1] += fabs(uy - last[1]); }
        last[0] = ux; last[1] = uy;
        W[1] += ux * dt;  /* axis_map (y, z) */
        W[2] += uy * dt;
    }
    return sqe[0] + sqe[1] + sq[0] + tv[1] + umax[0];  /* keep the work observable */
}

int main(int argc, char **argv) {
    long steps = argc > 1 ? atol(argv[1]) : 60000;
    int repeat = argc > 2 ? atoi(argv[2]) : 5;
    double *z = malloc(sizeof(double) * 2 * 4096);
    unsigned long long s = 88172645463325252ULL;
    for (int i = 0; i < 2 * 4096; i += 2) {  /* Box-Muller on xorshift64 uniforms */
        double u1, u2;
        s ^= s << 13; s ^= s >> 7; s ^= s << 17; u1 = ((s >> 11) + 0.5) / 9007199254740992.0;
        s ^= s << 13; s ^= s >> 7; s ^= s << 17; u2 = ((s >> 11) + 0.5) / 9007199254740992.0;
        z[i] = sqrt(-2 * log(u1)) * cos(2 * M_PI * u2);
        z[i + 1] = sqrt(-2 * log(u1)) * sin(2 * M_PI * u2);
    }
    double best = 1e30, check = 0;
    for (int r = 0; r < repeat; r++) {
        struct timespec a, b;
        clock_gettime(CLOCK_MONOTONIC, &a);
        check += run(steps, z);
        clock_gettime(CLOCK_MONOTONIC, &b);
        double us = ((b.tv_sec - a.tv_sec) * 1e6 + (b.tv_nsec - a.tv_nsec) / 1e3) / steps;
        if (us < best) best = us;
    }
    printf("%.6f %g\n", best, check);
    free(z);
    return 0;
}
