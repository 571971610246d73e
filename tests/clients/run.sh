#!/usr/bin/env bash
# Run every client check (tests/clients/check_*.py) against a kanegen binary,
# with the clients people use (FMPy, python-control) from the Python
# registry, in a virtual environment created on first use and reused after.
#
# Usage: tests/clients/run.sh KANEGEN_BINARY
# Environment: CLIENT_VENV (default target/client-venv), PYTHON (default
# python3, the interpreter that creates the venv), CLIENT_WORK (default: a
# fresh temporary folder for the checks' files).
# Each check is called as `VENV/bin/python CHECK KANEGEN_BINARY WORKDIR`
# (WORKDIR is its own subfolder); the script fails if any check fails.
set -euo pipefail
cd "$(dirname "$0")/../.."

if [ $# -ne 1 ]; then
    echo "usage: tests/clients/run.sh KANEGEN_BINARY" >&2
    exit 2
fi
kanegen=$(realpath "$1")
if [ ! -x "$kanegen" ]; then
    echo "tests/clients/run.sh: $1 is not an executable kanegen binary" >&2
    exit 2
fi

venv=${CLIENT_VENV:-target/client-venv}
python=${PYTHON:-python3}
packages=(fmpy control numpy scipy)
if ! "$venv/bin/python" -c 'import fmpy, control, numpy, scipy' >/dev/null 2>&1; then
    if ! command -v "$python" >/dev/null 2>&1; then
        echo "tests/clients/run.sh: $python not found: the client checks need Python 3 with venv" >&2
        exit 1
    fi
    echo "creating the client venv $venv (${packages[*]})"
    start=$(date +%s)
    rm -rf "$venv"
    "$python" -m venv "$venv"
    "$venv/bin/pip" install --quiet --disable-pip-version-check "${packages[@]}"
    echo "venv ready in $(( $(date +%s) - start )) s"
fi
"$venv/bin/python" -c 'import fmpy, control, numpy; print("clients: fmpy", fmpy.__version__, "| control", control.__version__, "| numpy", numpy.__version__)'

work=${CLIENT_WORK:-$(mktemp -d)}
mkdir -p "$work"
failed=()
ran=0
for check in tests/clients/check_*.py; do
    [ -e "$check" ] || continue
    name=$(basename "$check" .py)
    echo
    echo "--> $name"
    ran=$((ran + 1))
    if ! "$venv/bin/python" "$check" "$kanegen" "$work/$name"; then
        failed+=("$name")
    fi
done
echo
if [ "$ran" -eq 0 ]; then
    echo "tests/clients/run.sh: no check_*.py found" >&2
    exit 1
fi
if [ ${#failed[@]} -gt 0 ]; then
    echo "client checks failed: ${failed[*]} (files in $work)" >&2
    exit 1
fi
echo "all $ran client checks passed"
