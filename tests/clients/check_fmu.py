"""Check `kanegen export fmu` with FMPy, the real client (issue 16).

Usage: PYTHON tests/clients/check_fmu.py KANEGEN_BINARY WORKDIR

For each case of `scenes` below (the seed's lateral translation, a stiff
spin-up, constants tuned in the FMU, a motion signal as an input): export the FMU, validate it with
`fmpy.validation.validate_fmu` (no problem allowed), simulate it with FMPy as
co-simulation (the FMU's own Radau IIA integrator, relative tolerance 1e-10)
and as model exchange (FMPy's CVode, relative tolerance 1e-10), run
`kanegen simulate` on the same scene, and compare every output column at
the CSV's times. Pass: every difference is below 1e-6 of the peak |tip
deflection| (the largest |value| over the output columns of `kanegen
simulate`), the issue's criterion. Prints the measured errors and the
export times; exits 0 on success, 1 with a message naming the scene, the
column and the error otherwise, 2 on a usage error.
"""

import csv
import os
import re
import subprocess
import sys
import time

TOLERANCE = 1e-6  # of the peak |tip deflection|, issue 16
RTOL = 1e-10  # FMPy: co-simulation (passed to fmi2SetupExperiment) and CVode

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCENES = os.path.join(ROOT, "examples", "scenes")


def scenes(workdir):
    """The cases: (label, scene to export, scene for `kanegen simulate`,
    FMU parameter start values, input function, interfaces).

    - the lateral-translation seed scene as it is;
    - the Ts = 15 s spin-up with its axial mode (eigenvalues near 7,000 rad/s
      next to bending modes near 1 rad/s: stiff), as it is too (30 s);
    - tuned constants: the lateral FMU with `EIzz` set to 2e4 through FMPy's
      start values (a parameter, before initialization), against `kanegen
      simulate` of the scene with `ei_zz = 2e4`;
    - an input: the lateral scene with `v2 = { kind = "input" }`, 5 s, driven
      by FMPy in co-simulation with communication steps h = 1e-3 s, against
      the scene as it is (`v2 = 10 (1 - cos t)`). A co-simulation master holds
      an input over each step; FMPy applies the sample at the step's start,
      so the samples are taken at the step's midpoint, `dv2(t_k + h/2)`: the
      midpoint rule, whose error is about h^2/24 of the forcing's curvature,
      4e-8 of its amplitude, well below the 1e-6 criterion. Not as model
      exchange: FMPy's CVode loop (0.3.32) changes continuous inputs only
      between output points, after CVode has stepped past them, which its
      error test cannot pass for a smooth input (it works for a constant
      one); that is FMPy's limitation, not the FMU's.
    """
    lateral = os.path.join(SCENES, "lateral-translation.toml")
    spin = os.path.join(SCENES, "spin-up-ts15.toml")
    with open(spin, encoding="utf-8") as f:
        if not re.search(r"^axial\s*=\s*[1-9]", f.read(), re.M):
            raise SystemExit(f"check_fmu: {spin} has no axial mode; the stiff case needs one")
    with open(lateral, encoding="utf-8") as f:
        text = f.read()
    stiffer = os.path.join(workdir, "lateral-eizz-2e4.toml")
    with open(stiffer, "w", encoding="utf-8") as f:
        f.write(re.sub(r"^ei_zz = .*$", "ei_zz = 2.0e4", text, count=1, flags=re.M))
    short = re.sub(r"^t_end = .*$", "t_end = 5.0", text, count=1, flags=re.M)
    short = re.sub(r"^output_every = .*$", "output_every = 0.001", short, count=1, flags=re.M)
    lateral_short = os.path.join(workdir, "lateral-5s.toml")
    with open(lateral_short, "w", encoding="utf-8") as f:
        f.write(short)
    driven = os.path.join(workdir, "lateral-v2-input.toml")
    with open(driven, "w", encoding="utf-8") as f:
        f.write(re.sub(r"^v2 = .*$", 'v2 = { kind = "input" }', short, count=1, flags=re.M))

    def v2_samples(t_end, h=1e-3):
        import numpy as np

        t = np.arange(0.0, t_end + h + 1e-12, h)
        mid = t + h / 2  # held over [t, t + h]: the midpoint rule
        u = np.zeros(len(t), dtype=[("time", float), ("v2", float), ("dv2", float)])
        u["time"], u["v2"], u["dv2"] = t, 10.0 * (1.0 - np.cos(mid)), 10.0 * np.sin(mid)
        return u

    both = ("co-simulation", "model-exchange")
    return [
        ("lateral-translation", lateral, lateral, None, None, both),
        ("spin-up-ts15 (axial mode)", spin, spin, None, None, both),
        ("lateral, EIzz = 2e4 set in the FMU", lateral, stiffer, {"EIzz": 2.0e4}, None, both),
        ("lateral, v2 as an input", driven, lateral_short, None, v2_samples, ("co-simulation",)),
    ]


def fail(msg):
    print(f"check_fmu: FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def run(cmd):
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        fail(f"`{' '.join(cmd)}` exited {p.returncode}:\n{p.stderr}{p.stdout}")
    return p


def read_csv(path):
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    header, data = rows[0], [[float(v) for v in r] for r in rows[1:] if r]
    return header, data


def compare(label, mode, header, data, result, peak):
    """Largest |FMU - kanegen simulate| over the output columns, at the CSV's
    times (FMPy's result rows are the communication / output points)."""
    import numpy as np

    t_csv = np.array([r[0] for r in data])
    t_fmu = np.asarray(result["time"])
    worst = (0.0, None)
    for k, name in enumerate(header):
        if k == 0:
            continue
        if name not in result.dtype.names:
            fail(f"{label} ({mode}): the FMU has no output `{name}` (has {result.dtype.names})")
        want = np.array([r[k] for r in data])
        # FMPy's grid is start + i * output_interval, the CSV's the same:
        # matching times are compared directly; any other is interpolated
        # (never happens when the grids agree, which is checked).
        got = np.interp(t_csv, t_fmu, np.asarray(result[name]))
        err = float(np.max(np.abs(got - want)))
        if err > worst[0] or worst[1] is None:
            worst = (err, name)
    gap = float(np.max(np.min(np.abs(t_fmu[None, :] - t_csv[:, None]), axis=1)))
    if len(t_fmu) < len(t_csv) or t_fmu[-1] < t_csv[-1] - 1e-9:
        fail(f"{label} ({mode}): FMPy stopped at t = {t_fmu[-1]}, the CSV runs to {t_csv[-1]}")
    rel = worst[0] / peak
    print(
        f"  {mode:<14} max |error| = {worst[0]:.3e} m ({rel:.2e} of the peak, "
        f"worst column {worst[1]}; time grids differ by {gap:.1e} s)"
    )
    if not rel < TOLERANCE:
        fail(
            f"{label} ({mode}): column {worst[1]} differs from kanegen simulate by "
            f"{worst[0]:.3e} = {rel:.2e} of the peak |tip deflection| (allowed {TOLERANCE:g})"
        )
    return rel


def main():
    if len(sys.argv) != 3:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    kanegen, workdir = sys.argv[1], sys.argv[2]
    os.makedirs(workdir, exist_ok=True)
    try:
        from fmpy import simulate_fmu
        from fmpy.validation import validate_fmu
    except ImportError as e:
        fail(f"FMPy is not installed in {sys.executable}: {e}")
    for label, scene, reference, start_values, inputs, interfaces in scenes(workdir):
        stem = re.sub(r"[^A-Za-z0-9]+", "-", label).strip("-")
        fmu = os.path.join(workdir, f"{stem}.fmu")
        out_csv = os.path.join(workdir, f"{stem}.csv")
        print(f"{label}: {scene}")
        t0 = time.monotonic()
        run([kanegen, "export", "fmu", scene, "-o", fmu])
        t_export = time.monotonic() - t0
        print(f"  export         {t_export:.2f} s, {os.path.getsize(fmu)} bytes")
        problems = validate_fmu(fmu)
        if problems:
            fail(f"{label}: validate_fmu found problems:\n  " + "\n  ".join(problems))
        print("  validate_fmu   no problems")
        t0 = time.monotonic()
        run([kanegen, "simulate", reference, "-o", out_csv])
        print(f"  simulate       {time.monotonic() - t0:.2f} s")
        header, data = read_csv(out_csv)
        if header[0] != "t" or len(header) < 2:
            fail(f"{label}: unexpected CSV header {header}")
        peak = max(abs(v) for r in data for v in r[1:])
        if not peak > 0:
            fail(f"{label}: the tip never moves (peak 0); nothing to compare")
        dt = data[1][0] - data[0][0]
        t_end = data[-1][0]
        print(f"  peak |tip deflection| = {peak:.6g} m, {len(data)} rows to t = {t_end:g}")
        for mode, kwargs in [
            ("co-simulation", dict(fmi_type="CoSimulation")),
            ("model-exchange", dict(fmi_type="ModelExchange", solver="CVode")),
        ]:
            if mode not in interfaces:
                continue
            if start_values:
                kwargs["start_values"] = start_values
            if inputs:
                kwargs["input"] = inputs(t_end)
            t0 = time.monotonic()
            try:
                result = simulate_fmu(
                    fmu,
                    start_time=0.0,
                    stop_time=t_end,
                    output_interval=dt,
                    relative_tolerance=RTOL,
                    output=header[1:],
                    **kwargs,
                )
            except Exception as e:  # FMPy raises on any fmi2Error
                fail(f"{label} ({mode}): simulate_fmu failed: {e}")
            elapsed = time.monotonic() - t0
            compare(label, mode, header, data, result, peak)
            print(f"  {'':<14} ({elapsed:.2f} s in FMPy)")
    print("check_fmu: ok")


if __name__ == "__main__":
    main()
