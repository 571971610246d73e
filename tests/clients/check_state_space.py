"""kanegen export state-space, checked with python-control (the real client).

Usage: PYTHON tests/clients/check_state_space.py KANEGEN_BINARY WORKDIR

Exports examples/scenes/spin-axial-constant.toml (HDV spinning at a
constant w1 = 3 rad/s) and checks, with python-control:

- `control.ss(A, B, C, D)` builds from the JSON (B and D are `[]` without
  inputs: see `state_space_system` for the shapes python-control wants);
- its free response from `x0` (`control.initial_response` on the CSV's
  times) reproduces `kanegen simulate` for the linear outputs (those not in
  `linearized_outputs`) to 1e-6 of the peak |tip deflection|;
- its poles match `kanegen frequencies` for the same model, modes,
  constants and spin to 1e-9 relative. `kanegen frequencies` analyses the
  whole model; a mode of a field the scene's specialization dropped (no
  state of that field in the JSON) has no pole, and is reported as such.

Prints the measured errors; exits nonzero with a message on failure.
"""

import csv
import json
import os
import subprocess
import sys

import control
import numpy as np

SCENE = "examples/scenes/spin-axial-constant.toml"
# The scene's model, modes (axial, u2, u3), spin and beam, as
# `kanegen frequencies` takes them (its defaults are the same beam; given
# explicitly so that a change of defaults cannot pass unnoticed).
FREQUENCIES_ARGS = [
    "hdv", "--modes", "1,2,2", "--spin", "w1", "--speeds", "3:3:1",
    "--length", "10", "--mass-per-length", "1.2", "--ea", "2.8e7", "--ei", "1.4e4",
]
RESPONSE_TOL = 1e-6  # of the peak |tip deflection|
POLE_TOL = 1e-9  # relative


def fail(message):
    print(f"check_state_space: FAIL: {message}", file=sys.stderr)
    sys.exit(1)


def run(cmd, cwd):
    r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if r.returncode != 0:
        fail(f"`{' '.join(cmd)}` exited with {r.returncode}:\n{r.stderr}")
    return r


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def state_space_system(ss):
    """`control.ss` from the exported JSON.

    A is n x n, C is m x n; B (n x p) and D (m x p) are `[]` when the scene
    has no inputs (p = 0). python-control 0.10 reads a (1, 0) matrix as
    empty, so a system with no inputs is given one zero input column (it
    changes nothing: no input drives it).
    """
    n, p, m = len(ss["states"]), len(ss["inputs"]), len(ss["outputs"])
    a = np.array(ss["A"], dtype=float).reshape(n, n)
    c = np.array(ss["C"], dtype=float).reshape(m, n)
    b = np.array(ss["B"], dtype=float).reshape(n, p)
    d = np.array(ss["D"], dtype=float).reshape(m, p)
    if p == 0:
        b, d = np.zeros((n, 1)), np.zeros((m, 1))
    return control.ss(a, b, c, d)


def main():
    if len(sys.argv) != 3:
        fail("usage: check_state_space.py KANEGEN_BINARY WORKDIR")
    kanegen = os.path.abspath(sys.argv[1])
    work = os.path.abspath(sys.argv[2])
    repo = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    os.makedirs(work, exist_ok=True)
    ss_path = os.path.join(work, "spin-axial-constant.ss.json")
    sim_path = os.path.join(work, "spin-axial-constant.csv")
    freq_path = os.path.join(work, "spin-axial-constant.frequencies.csv")

    run([kanegen, "export", "state-space", SCENE, "-o", ss_path], repo)
    run([kanegen, "simulate", SCENE, "-o", sim_path], repo)
    run([kanegen, "frequencies", *FREQUENCIES_ARGS, "-o", freq_path, "--plot", os.path.join(work, "campbell")], repo)

    with open(ss_path) as f:
        ss = json.load(f)
    for key in ["A", "B", "C", "D", "x0", "states", "inputs", "outputs", "model", "scene", "generator", "at"]:
        if key not in ss:
            fail(f"{ss_path}: no `{key}`")
    if ss["B"] != [] or ss["D"] != [] or ss["inputs"] != []:
        fail(f"{ss_path}: the scene has no inputs, so B, D and inputs must be []")
    sys_ss = state_space_system(ss)

    # Free response from x0 on the CSV's times.
    header, rows = read_csv(sim_path)
    times = np.array([float(r[0]) for r in rows])
    result = control.initial_response(sys_ss, T=times, X0=np.array(ss["x0"]))
    y = np.atleast_2d(result.outputs)
    linear = [o for o in ss["outputs"] if o not in ss["linearized_outputs"]]
    if not linear:
        fail("no linear output to compare")
    err, peak = 0.0, 0.0
    for name in linear:
        if name not in header:
            fail(f"{sim_path}: no column `{name}`")
        k = ss["outputs"].index(name)
        col = header.index(name)
        ref = np.array([float(r[col]) for r in rows])
        peak = max(peak, float(np.max(np.abs(ref))))
        err = max(err, float(np.max(np.abs(y[k] - ref))))
    rel = err / peak
    print(
        f"free response (control.initial_response) vs kanegen simulate, outputs {', '.join(linear)} "
        f"at {len(times)} times: max error {err:.3e} = {rel:.3e} of the peak {peak:.6g} (tolerance {RESPONSE_TOL:g})"
    )
    if not rel <= RESPONSE_TOL:
        fail(f"free response differs by {rel:.3e} of the peak")

    # Poles against kanegen frequencies (rows of the one speed, HDV).
    fheader, frows = read_csv(freq_path)
    fi = {name: fheader.index(name) for name in ["frequency", "growth_rate", "field", "model"]}
    modes = [
        (complex(float(r[fi["growth_rate"]]), float(r[fi["frequency"]])), r[fi["field"]])
        for r in frows
        if r[fi["model"]] == "hdv"
    ]
    poles = control.poles(sys_ss)
    upper = sorted((p for p in poles if p.imag > 0), key=lambda p: p.imag)
    if len(upper) != len(poles) // 2:
        fail(f"expected {len(poles) // 2} conjugate pairs, got poles {poles}")
    matched = set()
    worst = 0.0
    for p in upper:
        k, rel = min(
            ((k, abs(s - p) / abs(s)) for k, (s, _) in enumerate(modes)),
            key=lambda kr: kr[1],
        )
        if k in matched:
            fail(f"two poles match the mode at {modes[k][0]}")
        matched.add(k)
        worst = max(worst, rel)
    kept_fields = {s.split("[")[0] for s in ss["states"] if not s.startswith("der(")}
    dropped = [(s, f) for k, (s, f) in enumerate(modes) if k not in matched]
    for s, field in dropped:
        if field in kept_fields:
            fail(f"the {field} mode at {s.imag:.9g} rad/s has no pole")
    print(
        f"poles (control.poles) vs kanegen frequencies: {len(upper)} pairs, worst relative difference {worst:.3e} (tolerance {POLE_TOL:g})"
        + "".join(f"; no pole for the {f} mode at {s.imag:.6g} rad/s (field not in the exported state)" for s, f in dropped)
    )
    if not worst <= POLE_TOL:
        fail(f"poles differ by {worst:.3e} relative")
    print("check_state_space: ok")


if __name__ == "__main__":
    main()
