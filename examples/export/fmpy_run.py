"""Run a kanegen FMU with FMPy, as co-simulation and as model exchange.

    kanegen export fmu examples/scenes/spin-up-ts15.toml -o spin-up.fmu
    python examples/export/fmpy_run.py spin-up.fmu 30 0.02

Prints the peak |tip_u2| of both runs and their largest difference. The
FMU's parameters (the model's constants) can be set before initialization
through `start_values`, e.g. `{"EIzz": 2.0e4}`.
"""

import sys

from fmpy import simulate_fmu


def main():
    fmu, t_end, dt = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
    cs = simulate_fmu(fmu, fmi_type="CoSimulation", stop_time=t_end, output_interval=dt,
                      relative_tolerance=1e-10)
    me = simulate_fmu(fmu, fmi_type="ModelExchange", solver="CVode", stop_time=t_end,
                      output_interval=dt, relative_tolerance=1e-10)
    name = "tip_u2"
    print(f"co-simulation:  peak |{name}| = {max(abs(cs[name])):.6g} m")
    print(f"model exchange: peak |{name}| = {max(abs(me[name])):.6g} m")
    print(f"largest difference: {max(abs(cs[name] - me[name])):.3e} m")


if __name__ == "__main__":
    main()
