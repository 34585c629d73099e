#!/usr/bin/env bash
# The built wheel on every Python clrender supports: install it alone into a fresh venv (from the
# package index), list the bundled examples and render one, outside the source tree.
#   bash benchmarks/check_wheel.sh [python3.11 python3.12 python3.13]
set -uo pipefail
cd "$(dirname "$0")/.."
pythons=("$@")
[ ${#pythons[@]} -gt 0 ] || pythons=(python3.11 python3.12 python3.13)
dist=$(mktemp -d)
pip wheel -q --no-deps -w "$dist" . || exit 1
wheel=$(ls "$dist"/clrender-*.whl)
status=0
for py in "${pythons[@]}"; do
    if ! command -v "$py" >/dev/null; then echo "$py: not found"; status=1; continue; fi
    tag=$(basename "$py")
    venv="$dist/venv-$tag"
    work="$dist/work-$tag"
    log="$dist/$tag.log"
    mkdir -p "$work"
    if "$py" -m venv "$venv" && "$venv/bin/pip" install -q "$wheel" >"$log" 2>&1 \
        && (cd "$work" && "$venv/bin/clrender" examples >/dev/null \
            && "$venv/bin/clrender" render --example cornell_whitted --width 32 -o x.png -q) \
        && test -s "$work/x.png"; then
        echo "$py ($("$py" --version 2>&1)): installed and rendered"
    else
        echo "$py: FAILED (see $log)"; tail -3 "$log"; status=1
    fi
done
exit $status
