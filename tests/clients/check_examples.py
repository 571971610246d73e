"""Run the README's Python export examples (examples/export/*.py) as a user would.

Usage: PYTHON tests/clients/check_examples.py KANEGEN_BINARY WORKDIR

`fmpy_run.py` on the FMU of the Ts = 15 s spin-up: co-simulation and model
exchange must agree to 1e-6 of the peak |tip_u2| (the issue's criterion;
tests/clients/check_fmu.py checks both against `kanegen simulate`).
`control_poles.py` on the state space of the constant-spin scene must run
and print its poles. Exits 0 on success, 1 with a message otherwise.
"""

import os
import re
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def fail(msg):
    print(f"check_examples: FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def run(cmd):
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if p.returncode != 0:
        fail(f"`{' '.join(cmd)}` exited {p.returncode}:\n{p.stderr}{p.stdout}")
    return p.stdout


def main():
    if len(sys.argv) != 3:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    kanegen, work = os.path.abspath(sys.argv[1]), os.path.abspath(sys.argv[2])
    os.makedirs(work, exist_ok=True)
    fmu = os.path.join(work, "spin-up.fmu")
    run([kanegen, "export", "fmu", "examples/scenes/spin-up-ts15.toml", "-o", fmu])
    out = run([sys.executable, "examples/export/fmpy_run.py", fmu, "30", "0.02"])
    print(out, end="")
    peak = float(re.search(r"co-simulation:\s+peak \|tip_u2\| = (\S+) m", out).group(1))
    diff = float(re.search(r"largest difference: (\S+) m", out).group(1))
    if not diff < 1e-6 * peak:
        fail(f"fmpy_run.py: co-simulation and model exchange differ by {diff:e} m (peak {peak} m)")
    ss = os.path.join(work, "ss.json")
    run([kanegen, "export", "state-space", "examples/scenes/spin-axial-constant.toml", "-o", ss])
    out = run([sys.executable, "examples/export/control_poles.py", ss])
    print(out, end="")
    if "poles (rad/s):" not in out or "tip_u2" not in out:
        fail(f"control_poles.py printed no poles or no tip_u2:\n{out}")
    print("check_examples: ok")


if __name__ == "__main__":
    main()
