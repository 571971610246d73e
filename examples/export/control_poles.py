"""State-space matrices from kanegen into python-control.

    kanegen export state-space examples/scenes/spin-axial-constant.toml -o ss.json
    python examples/export/control_poles.py ss.json

Prints the poles (natural frequencies of the spinning beam) and the free
response of the outputs from the scene's initial state. python-control 0.10
refuses a system without inputs, so a zero input column is added when the
scene has none (docs/export-state-space.md).
"""

import json
import sys

import control
import numpy as np


def main():
    d = json.load(open(sys.argv[1], encoding="utf-8"))
    a = np.array(d["A"])
    n, m = a.shape[0], len(d["outputs"])
    b = np.array(d["B"]).reshape(n, -1) if d["B"] else np.zeros((n, 1))
    c = np.array(d["C"]).reshape(m, n)
    dd = np.array(d["D"]).reshape(m, -1) if d["D"] else np.zeros((m, 1))
    sys_ = control.ss(a, b, c, dd)
    poles = sorted(control.poles(sys_), key=lambda s: (abs(s.imag), s.real))
    print("poles (rad/s):", ", ".join(f"{p.real:+.4g}{p.imag:+.6g}j" for p in poles))
    t = np.linspace(0.0, 2.0, 5)
    r = control.initial_response(sys_, T=t, X0=np.array(d["x0"]))
    for k, name in enumerate(d["outputs"]):
        print(name, np.round(np.atleast_2d(r.outputs)[k], 6))


if __name__ == "__main__":
    main()
