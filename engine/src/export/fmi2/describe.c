/* Part of kanegen (engine/src/export/fmi2/describe.c): prints the layout of a
   kernel of the C kernel API (prefix `kg`), one item a line, for the
   exporter that writes the FMU's modelDescription.xml. Reading the layout
   from the compiled kernel keeps the XML and the binary consistent by
   construction. Built and run at export time only; not part of the FMU. */
#include <stdio.h>

#include "kg.h"

#if !defined(KG_CONSTANTS_TUNABLE) || KG_CONSTANTS_TUNABLE
#define TUNABLE 1
#else
#define TUNABLE 0
#endif

int main(void) {
    int i;
    printf("kanegen-describe 1\n");
    printf("time_invariant %d\n", (int)(KG_TIME_INVARIANT));
    printf("constants_tunable %d\n", TUNABLE);
    for (i = 0; i < KG_N_STATES; i++) {
        printf("state %.17g %s\n", kg_x0[i], kg_state_names[i]);
    }
    for (i = 0; i < KG_N_OUTPUTS; i++) {
        printf("output %s\n", kg_output_names[i]);
    }
    for (i = 0; i < KG_N_CONSTANTS; i++) {
        printf("constant %.17g %s\n", kg_constant_values[i], kg_constant_names[i]);
    }
    for (i = 0; i < KG_N_INPUTS; i++) {
        printf("input %s\n", kg_input_names[i]);
    }
    printf("end\n");
    return 0;
}
