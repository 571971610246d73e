/* A kanegen C kernel driven by a C program of your own: the smallest use of
 * `kanegen export c`.
 *
 *   kanegen export c examples/scenes/lateral-translation.toml -o out --prefix kg
 *   cc -std=c99 -O2 -Iout examples/export/simulate.c out/kg.c -lm -o simulate
 *   ./simulate 20 0.02 > tip.csv      # t_end, output step
 *
 * It integrates x' = f(t, x, u) from the scene's initial state with the
 * classical fourth-order Runge-Kutta method at a fixed step (the lateral
 * translation scene is not stiff; a stiff scene, such as a spin-up with
 * axial modes, needs an implicit method: the FMU's co-simulation integrator
 * in engine/src/export/fmi2/fmu.c is one), and prints `t,` and the
 * outputs as CSV, the header named by the kernel. An optional third argument
 * `NAME=VALUE` sets one of the model's constants (e.g. `EIzz=2e4`) before
 * assembly.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "kg.h"

#define N KG_N_STATES

static void rk4(const kg_model *m, double t, double h, double *x, const double *u) {
    double k1[N], k2[N], k3[N], k4[N], y[N];
    int i;
    kg_rhs(m, t, x, u, k1);
    for (i = 0; i < N; i++) y[i] = x[i] + 0.5 * h * k1[i];
    kg_rhs(m, t + 0.5 * h, y, u, k2);
    for (i = 0; i < N; i++) y[i] = x[i] + 0.5 * h * k2[i];
    kg_rhs(m, t + 0.5 * h, y, u, k3);
    for (i = 0; i < N; i++) y[i] = x[i] + h * k3[i];
    kg_rhs(m, t + h, y, u, k4);
    for (i = 0; i < N; i++) x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
}

int main(int argc, char **argv) {
    static kg_model model;
    double constants[KG_N_CONSTANTS > 0 ? KG_N_CONSTANTS : 1];
    double u[KG_N_INPUTS > 0 ? KG_N_INPUTS : 1] = {0.0}; /* inputs, if any, held at zero */
    double x[N], y[KG_N_OUTPUTS > 0 ? KG_N_OUTPUTS : 1];
    double t_end = argc > 1 ? atof(argv[1]) : 1.0;
    double dt = argc > 2 ? atof(argv[2]) : 0.01;
    int substeps = 50; /* RK4 steps per output step */
    long k, steps;
    int i, status;

    memcpy(constants, kg_constant_values, sizeof(double) * KG_N_CONSTANTS);
    if (argc > 3) {
        const char *eq = strchr(argv[3], '=');
        int found = 0;
        for (i = 0; eq != NULL && i < KG_N_CONSTANTS; i++) {
            if (strlen(kg_constant_names[i]) == (size_t)(eq - argv[3]) &&
                strncmp(kg_constant_names[i], argv[3], (size_t)(eq - argv[3])) == 0) {
                constants[i] = atof(eq + 1);
                found = 1;
            }
        }
        if (!found) {
            fprintf(stderr, "`%s`: expected NAME=VALUE with NAME one of the model's constants\n", argv[3]);
            return 2;
        }
    }
    status = kg_init(&model, constants);
    if (status != 0) {
        fprintf(stderr, "kg_init failed (%d): %s\n", status,
                status == 1 ? "a constant is not finite" : "the mass matrix is singular");
        return 1;
    }
    memcpy(x, kg_x0, sizeof x);

    printf("t");
    for (i = 0; i < KG_N_OUTPUTS; i++) printf(",%s", kg_output_names[i]);
    printf("\n");
    steps = (long)(t_end / dt + 0.5);
    for (k = 0; k <= steps; k++) {
        double t = k * dt;
        kg_outputs(&model, t, x, u, y);
        printf("%.17g", t);
        for (i = 0; i < KG_N_OUTPUTS; i++) printf(",%.17g", y[i]);
        printf("\n");
        for (i = 0; i < substeps && k < steps; i++) rk4(&model, t + i * dt / substeps, dt / substeps, x, u);
    }
    return 0;
}
